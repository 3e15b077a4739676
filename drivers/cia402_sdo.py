"""Configuring one drive over SDO at bring-up: check what it is, then write its settings.

:func:`configure_drive` reads the device type (0x1000: a CiA 402 drive) and the supported
drive modes (0x6502: cyclic synchronous position), then makes the writes of
:func:`drivers.cia402_config.drive_configuration` in their order. :class:`Cia402Master`
runs it for every node between the boot-ups and NMT start.

Errors: :class:`~drivers.errors.NodeConfigError`, naming the node and the object.
"""

from __future__ import annotations

from canopen.sdo import SdoAbortedError, SdoClient, SdoCommunicationError

from drivers.cia402 import MODE_CSP
from drivers.cia402_config import MasterConfig, drive_configuration
from drivers.errors import NodeConfigError


def configure_drive(sdo: SdoClient, node_id: int, min_counts: int, max_counts: int,
                    counts_per_rev: int, cfg: MasterConfig) -> None:
    """Check that node ``node_id`` is a CSP-capable CiA 402 drive and configure it.

    Raises:
        NodeConfigError: the node is not such a drive, or an SDO access failed (the
            object, and the abort code or the communication error).
    """
    device_type = sdo_read(sdo, node_id, 0x1000, 0, "device type")
    if device_type & 0xFFFF != 402:
        raise NodeConfigError(node_id, "device type 0x1000",
                              f"0x{device_type:08X} is not a CiA 402 drive")
    modes = sdo_read(sdo, node_id, 0x6502, 0, "supported drive modes")
    if not modes & (1 << (MODE_CSP - 1)):
        raise NodeConfigError(node_id, "supported drive modes 0x6502",
                              f"0x{modes:08X} lacks cyclic synchronous position (bit 7)")
    for idx, sub, v, what in drive_configuration(node_id, min_counts, max_counts,
                                                 counts_per_rev, cfg):
        var = sdo[idx] if sub == 0 else sdo[idx][sub]
        try:
            var.raw = v
        except SdoAbortedError as exc:
            raise NodeConfigError(node_id, f"0x{idx:04X}:{sub} {what} = {v}",
                                  f"refused, SDO abort 0x{exc.code:08X}") from None
        except SdoCommunicationError as exc:
            raise NodeConfigError(node_id, f"0x{idx:04X}:{sub} {what}", str(exc)) from None


def sdo_read(sdo: SdoClient, node_id: int, index: int, sub: int, what: str) -> int:
    """One SDO upload as an int.

    Raises:
        NodeConfigError: naming the node, the object and the abort or the error.
    """
    try:
        return int((sdo[index] if sub == 0 else sdo[index][sub]).raw)
    except SdoAbortedError as exc:
        raise NodeConfigError(node_id, f"0x{index:04X}:{sub} {what}",
                              f"SDO abort 0x{exc.code:08X}") from None
    except SdoCommunicationError as exc:
        raise NodeConfigError(node_id, f"0x{index:04X}:{sub} {what}", str(exc)) from None
