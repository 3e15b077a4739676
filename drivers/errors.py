"""Errors of the CAN servo bus, one branch of the project's exception tree.

- :class:`CanBusError` — root of every error the CAN stack raises on purpose
  (a :class:`~gaits.errors.SnakectlError`).
- :class:`BusConfigError` — a bus setting (interface, channel, bitrate) that cannot work;
  also a :class:`ValueError`.
- :class:`BusOpenError` — python-can could not open the bus (no such interface, no server).
- :class:`BootUpError` — NMT bring-up timed out; names the nodes that never booted.
- :class:`NodeConfigError` — an SDO write or read during configuration failed; names the
  node, the object and the abort.
- :class:`TargetError` — joint targets handed to the master that are not finite or of the
  wrong length; also a :class:`ValueError`.
"""

from __future__ import annotations

from gaits.errors import SnakectlError


class CanBusError(SnakectlError):
    """Base of every error the CAN servo stack raises on purpose."""


class BusConfigError(CanBusError, ValueError):
    """A bus setting is wrong: the message names the setting, the value and the rule."""


class BusOpenError(CanBusError):
    """The bus could not be opened (interface missing, kernel without CAN, no server)."""


class BootUpError(CanBusError):
    """Not every expected node booted in time; :attr:`missing` lists their node ids."""

    def __init__(self, missing: list[int], names: list[str], timeout_s: float) -> None:
        self.missing = missing
        self.names = names
        self.timeout_s = timeout_s
        who = ", ".join(f"{n} ({nm})" for n, nm in zip(missing, names, strict=True))
        super().__init__(f"no boot-up within {timeout_s:g} s from node(s) {who}")


class NodeConfigError(CanBusError):
    """A node refused or did not answer an SDO access during configuration.

    :attr:`index`, :attr:`subindex` name the object and :attr:`abort_code` the SDO abort
    (CiA 301) where there was one, else they are None."""

    def __init__(self, node_id: int, what: str, reason: str, *, index: int | None = None,
                 subindex: int | None = None, abort_code: int | None = None) -> None:
        self.node_id = node_id
        self.what = what
        self.reason = reason
        self.index = index
        self.subindex = subindex
        self.abort_code = abort_code
        super().__init__(f"node {node_id}: {what}: {reason}")


class TargetError(CanBusError, ValueError):
    """Joint targets that cannot be sent: wrong length or not finite (names joint and value)."""
