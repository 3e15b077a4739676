"""The daemon's view of the robot's joints: one small interface, two kinds of backend.

Like a ros2_control hardware component, a backend is read and written once per cycle with
the cycle's time as an argument. The real robot and the simulated drives both sit behind
:class:`CanHardware` (the CAN master does not care which answers on the bus); tests may
use any object with the same methods.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import numpy as np

from drivers.cia402 import DriveState
from drivers.cia402_master_state import MasterState
from gaits.arrays import FloatArray

if TYPE_CHECKING:
    import can

    from drivers.cia402_master import Cia402Master
    from drivers.cia402_master_state import ImuStatus


@dataclass(frozen=True, slots=True)
class HardwareState:
    """What a backend reports at the start of a cycle."""

    t_s: float
    positions_rad: np.ndarray  # (12,) joint order, as the drives report them
    enabled: bool  # every drive in operation enabled: targets are followed
    fault: str | None  # why the joints cannot be driven (naming the node), else None
    lost: tuple[int, ...] = ()  # node ids that stopped answering
    node_ids: tuple[int, ...] = ()  # node order of drive_states
    drive_states: tuple[str, ...] = ()  # each node's CiA 402 state as the bus reports it
    #: the IMU (a robot with one): its last reading with the SYNC it answers, ``lost`` and
    #: the problem naming it when it stopped answering (not a fault: the joints go on)
    imu: ImuStatus | None = None


class Recovery(Protocol):
    """A recovery under way (:meth:`Hardware.begin_recovery`): the loop polls ``done``."""

    @property
    def done(self) -> bool: ...

    @property
    def error(self) -> str | None:
        """Why the hardware could not be brought back (naming the nodes), once done."""

    def describe(self) -> str: ...


class Ready:
    """A recovery with nothing to do (a backend that never loses a node)."""

    done = True
    error = None

    def describe(self) -> str:
        return "nothing to bring back"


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

    def begin_recovery(self, t_s: float) -> Recovery:
        """Start bringing back what a fault took (a node that rebooted, a bus that was
        lost) without blocking: the loop keeps cycling and polls the result."""

    def reset(self, t_s: float) -> str | None:
        """Leave a fault or e-stop with the drives disabled (after a finished recovery);
        why not, if it cannot."""


class _MasterRecovery:
    """:meth:`Cia402Master.recover` on a thread of its own (it blocks on SDO answers)."""

    def __init__(self, master: Cia402Master, reopen: Callable[[], can.BusABC] | None) -> None:
        self._master = master
        self._error: str | None = None
        self._done = threading.Event()
        back, silent = master.needs_restore(master.read_clock())
        self._what = ("reopen the CAN bus and bring every drive up" if master.bus_failed()
                      else f"bring up node(s) {[n.id for n in back]} again" if back
                      else "nodes silent: " + str([n.id for n in silent]) if silent
                      else "no node to bring up; reset the drives' faults")
        threading.Thread(target=self._run, args=(reopen,), name="can-recovery",
                         daemon=True).start()

    def _run(self, reopen: Callable[[], can.BusABC] | None) -> None:
        try:
            self._error = self._master.recover(reopen)
        finally:
            self._done.set()

    @property
    def done(self) -> bool:
        return self._done.is_set()

    @property
    def error(self) -> str | None:
        return self._error

    def describe(self) -> str:
        return self._what


class CanHardware:
    """:class:`Hardware` over the CiA 402 master (:class:`drivers.cia402_master.Cia402Master`).

    ``reopen`` opens the CAN bus again (the assembly's bus factory) for a recovery after
    the bus was lost.
    """

    def __init__(self, master: Cia402Master,
                 reopen: Callable[[], can.BusABC] | None = None) -> None:
        self.master = master
        self.reopen = reopen
        self._ids = tuple(n.id for n in master.nodes)
        self._states: tuple[DriveState, ...] = ()
        self._names: tuple[str, ...] = ()

    def read(self, t_s: float) -> HardwareState:
        s = self.master.read(t_s)
        if s.drive_states != self._states:  # the states' names, once per change
            self._states = s.drive_states
            self._names = tuple(d.value for d in s.drive_states)
        return HardwareState(t_s, s.positions_rad, s.master_state is MasterState.DRIVES_ENABLED,
                             s.fault, s.lost, self._ids, self._names, s.imu)

    def write(self, t_s: float, targets_rad: np.ndarray | None) -> None:
        self.master.write(t_s, targets_rad)

    def enable(self, t_s: float) -> None:
        self.master.enable()

    def disable(self, t_s: float) -> None:
        self.master.disable()

    def quick_stop(self, t_s: float, reason: str) -> None:
        self.master.quick_stop(reason)

    def begin_recovery(self, t_s: float) -> Recovery:
        return _MasterRecovery(self.master, self.reopen)

    def reset(self, t_s: float) -> str | None:
        m = self.master
        if m.state is MasterState.DRIVES_DISABLED:  # brought up again by the recovery
            return None
        if not m.fault_reset():
            lost = [n.id for n in m.nodes if n.lost]
            return ("drives not all answering" + (f" (lost: {lost})" if lost else "")
                    + "; bring the bus up again")
        m.disable()
        return None


class IdealJoints:
    """Joints that reach every target at once, with no bus: the daemon's own cost measured
    without one (``bench/loop.py``), and a stand-in hardware for tests of the assembly.
    ``calls`` lists the power requests it was given (``enable``, ``disable``,
    ``quick_stop``)."""

    def __init__(self, n: int) -> None:
        self.q = np.zeros(n)
        self.enabled = False
        self.ids = tuple(range(1, n + 1))
        self.calls: list[str] = []

    def read(self, t_s: float) -> HardwareState:
        state = "operation enabled" if self.enabled else "switch on disabled"
        return HardwareState(t_s, self.q.copy(), self.enabled, None, (), self.ids,
                             (state,) * len(self.ids))

    def write(self, t_s: float, targets_rad: FloatArray | None) -> None:
        if targets_rad is not None:
            self.q = np.asarray(targets_rad, dtype=np.float64)

    def enable(self, t_s: float) -> None:
        self.calls.append("enable")
        self.enabled = True

    def disable(self, t_s: float) -> None:
        self.calls.append("disable")
        self.enabled = False

    def quick_stop(self, t_s: float, reason: str) -> None:
        self.calls.append("quick_stop")
        self.enabled = False

    def begin_recovery(self, t_s: float) -> Ready:
        return Ready()

    def reset(self, t_s: float) -> None:
        return None
