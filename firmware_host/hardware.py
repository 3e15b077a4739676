"""The daemon's view of the robot's joints: one small interface, two kinds of backend.

Like a ros2_control hardware component, a backend is read and written once per cycle with
the cycle's time as an argument. The real robot and the simulated drives both sit behind
:class:`CanHardware` (the CAN master does not care which answers on the bus); tests may
use any object with the same methods.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np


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

    def __init__(self, master: object) -> None:
        self.master = master

    def read(self, t_s: float) -> HardwareState:
        s = self.master.read(t_s)  # type: ignore[attr-defined]
        return HardwareState(t_s, s.positions_rad, s.master_state == "active", s.fault, s.lost)

    def write(self, t_s: float, targets_rad: np.ndarray | None) -> None:
        self.master.write(t_s, targets_rad)  # type: ignore[attr-defined]

    def enable(self, t_s: float) -> None:
        self.master.enable()  # type: ignore[attr-defined]

    def disable(self, t_s: float) -> None:
        self.master.disable()  # type: ignore[attr-defined]

    def quick_stop(self, t_s: float, reason: str) -> None:
        self.master.quick_stop(reason)  # type: ignore[attr-defined]

    def reset(self, t_s: float) -> str | None:
        m = self.master
        if not m.fault_reset():  # type: ignore[attr-defined]
            lost = [n.id for n in m.nodes if n.lost]  # type: ignore[attr-defined]
            return ("drives not all answering" + (f" (lost: {lost})" if lost else "")
                    + "; bring the bus up again")
        m.disable()  # type: ignore[attr-defined]
        return None
