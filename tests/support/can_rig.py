"""The CiA 402 master and the 12 simulated drives on any bus backend, on one stepped clock.

Each connection is its own bus (its own socket on socketcan). A cycle advances the clock one
control period, runs the drives' timers and waits, bounded in wall time, until the drives
have seen the SYNC and every answering drive's TPDO has reached the master — asked through
:meth:`SimDriveSet.answered_last_sync` and :meth:`Cia402Master.answered`. Heartbeats and
consumer timeouts are then simulated time, so a slow machine (or a guest on QEMU's software
CPU, where Python runs ~20x slower) cannot trip them; only SDO transfers wait on the wall
clock (canopen's client), with a bound far above what a lossless bus needs.
"""

from __future__ import annotations

import time
from pathlib import Path

from drivers.canbus import CanBusConfig, open_bus
from drivers.cia402_config import MasterConfig
from drivers.cia402_master import Cia402Master
from drivers.cia402_master_state import MasterState
from gaits.robot import Robot
from sim.drives import SimDriveSet
from sim.imu_node import SimImuNode
from tests.support import EDS, IMU_EDS


class SteppedClock:
    def __init__(self, t0_s: float = 1000.0) -> None:
        self.t = t0_s

    def __call__(self) -> float:
        return self.t


class RigBase:
    """What every stepped master-and-drives rig of the tests does with its ``master``,
    ``drives`` and ``clock``; a rig builds them and says in :meth:`sleep` how one step's
    frames cross its bus."""

    master: Cia402Master
    drives: SimDriveSet
    clock: SteppedClock

    def sleep(self, dt: float) -> None:
        """Advance simulated time and run the drives' timers."""
        self.clock.t += max(dt, 1e-4)
        self.drives.tick(self.clock.t)

    def cycle(self, targets=None):
        st = self.master.read(self.clock.t)
        self.master.write(self.clock.t, targets)
        self.sleep(self.master.config.period_s)
        return st

    def up(self):
        self.master.bring_up()
        st = self.master.enable_and_wait(timeout_s=1.0)
        assert st.master_state is MasterState.DRIVES_ENABLED, st.fault
        return st

    def close(self) -> None:
        self.master.close()
        self.drives.close()


class SteppedRig(RigBase):
    """Master and drives on ``config``'s bus; ``wall_s`` bounds one step's wait for frames."""

    def __init__(self, config: CanBusConfig, robot: Robot, *, wall_s: float = 5.0,
                 sdo_timeout_s: float = 2.0, **master_kw: float) -> None:
        self.clock = SteppedClock()
        self.bus_config = config
        self.wall_s = wall_s
        self.drives = SimDriveSet(open_bus(config), robot, EDS, clock=self.clock).start()
        cfg = MasterConfig(sdo_timeout_s=sdo_timeout_s, **master_kw)
        self.master = Cia402Master(open_bus(config), robot, EDS, cfg, clock=self.clock,
                                   sleep=self.sleep)

    def sleep(self, dt: float) -> None:
        """Advance simulated time; wait until this step's SYNC has been answered."""
        super().sleep(dt)
        sync = self.master.sync_count
        deadline = time.monotonic() + self.wall_s
        while self.drives.sync_count < sync and time.monotonic() < deadline:
            time.sleep(0.0005)  # poll interval: until the drives have read this SYNC
        waiting = self.drives.answered_last_sync()[1]
        while waiting and time.monotonic() < deadline:
            got = set(self.master.answered(sync))
            waiting = [n for n in waiting if n not in got]
            time.sleep(0.0005)  # poll interval: until every answering node's TPDO is in
        # heartbeats and EMCYs of this step: no answer marks them received and neither side
        # counts the frames it sent or read, so the one wait left is a fixed millisecond
        time.sleep(0.001)


class ImuRig(SteppedRig):
    """:class:`SteppedRig` with the robot's IMU node beside the drives (on their network):
    a step also runs its heartbeat and waits for its two TPDOs while it answers."""

    def __init__(self, config: CanBusConfig, robot: Robot, imu_eds: Path = IMU_EDS,
                 **kw: float) -> None:
        super().__init__(config, robot, **kw)
        assert robot.imu is not None
        self.imu = SimImuNode(self.drives.network, robot.imu, imu_eds)
        self.drives.share_ids({0x600 + robot.imu.node_id})
        self.imu.start()

    def sleep(self, dt: float) -> None:
        self.clock.t += max(dt, 1e-4)
        self.drives.tick(self.clock.t)
        self.imu.tick(self.clock.t)
        sync = self.master.sync_count
        deadline = time.monotonic() + self.wall_s
        while (self.drives.sync_count < sync or self.imu.sync_count < sync) \
                and time.monotonic() < deadline:
            time.sleep(0.0005)  # poll interval: until the nodes have read this SYNC
        waiting = self.drives.answered_last_sync()[1] + (
            [self.imu.node_id] if self.imu.answering() else [])
        while waiting and time.monotonic() < deadline:
            got = set(self.master.answered(sync))
            waiting = [n for n in waiting if n not in got]
            time.sleep(0.0005)  # poll interval: until every answering node's TPDO is in
        time.sleep(0.001)  # heartbeats of this step (see SteppedRig.sleep)
