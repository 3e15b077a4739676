"""The daemon's view of the robot's joints: one small interface, two kinds of backend.

Like a ros2_control hardware component, a backend is read and written once per cycle with
the cycle's time as an argument. The real robot and the simulated drives both sit behind
:class:`CanHardware` (the CAN master does not care which answers on the bus); tests may
use any object with the same methods.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from drivers.cia402_master_state import MasterState

if TYPE_CHECKING:
    from drivers.cia402_master import Cia402Master


@dataclass(frozen=True, slots=True)
class HardwareState:
    """What a backend reports at the start of a cycle."""

    t_s: float
    positions_rad: np.ndarray  # (12,) joint order, as the drives report them
    enabled: bool  # every drive in operation enabled: targets are followed
    fault: str | None  # why the joints cannot be driven (naming the node), else None
    lost: tuple[int, ...] = ()  # node ids that stopped answering


class Hardware(Protocol):
    """The joints, read and written once per cycle."""

    def read(self, t_s: float) -> HardwareState: ...

    def write(self, t_s: float, targets_rad: np.ndarray | None) -> None:
        """Send the cycle's targets (``None``: hold the last ones; keep the bus cycling)."""

    def enable(self, t_s: float) -> None:
        """Start enabling the drives; :meth:`read` reports ``enabled`` once they are."""

    def disable(self, t_s: float) -> None: ...

    def quick_stop(self, t_s: float, reason: str) -> None:
        """Quick-stop every drive now."""

    def reset(self, t_s: float) -> str | None:
        """Leave a fault or e-stop with the drives disabled; why not, if it cannot."""


class CanHardware:
    """:class:`Hardware` over the CiA 402 master (:class:`drivers.cia402_master.Cia402Master`)."""

    def __init__(self, master: Cia402Master) -> None:
        self.master = master

    def read(self, t_s: float) -> HardwareState:
        s = self.master.read(t_s)
        return HardwareState(t_s, s.positions_rad, s.master_state is MasterState.DRIVES_ENABLED,
                             s.fault, s.lost)

    def write(self, t_s: float, targets_rad: np.ndarray | None) -> None:
        self.master.write(t_s, targets_rad)

    def enable(self, t_s: float) -> None:
        self.master.enable()

    def disable(self, t_s: float) -> None:
        self.master.disable()

    def quick_stop(self, t_s: float, reason: str) -> None:
        self.master.quick_stop(reason)

    def reset(self, t_s: float) -> str | None:
        m = self.master
        if not m.fault_reset():
            lost = [n.id for n in m.nodes if n.lost]
            return ("drives not all answering" + (f" (lost: {lost})" if lost else "")
                    + "; bring the bus up again")
        m.disable()
        return None
