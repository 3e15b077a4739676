"""Several robots in lockstep: one process, one simulated clock, every robot's body in one
MuJoCo model (:class:`sim.mujoco_fleet.MujocoFleetWorld`), each robot with its own daemon,
simulated drives and CAN bus, Zenoh session and pose stream — the one-robot lockstep rig
(:class:`snakectl.lockstep.LockstepRig`) once per robot, its body a view into the shared
world.

Each :meth:`FleetLockstep.cycle` is the one-robot cycle done for every robot at once:

1. every daemon steps at ``t`` (:meth:`LockstepRig.step_daemon`);
2. every robot's drives answer and run their timers (:meth:`LockstepRig.drives_after`);
3. when the bodies are due (every ``body_every`` cycles, the same for all), the shared
   world moves them all by one step, each by the angles its own drives reached
   (:meth:`MujocoFleetWorld.step`);
4. every robot's poses due at ``t + h`` are published and received
   (:meth:`LockstepRig.poses_at`).

A robot's run is then its run alone but for the others' bodies in the world: touching
them, it is pushed and stopped as a body is.
"""

from __future__ import annotations

import contextlib
import math
import os
from collections.abc import Mapping, Sequence

from firmware_host.cycle import CycleRecord
from gaits.maps import GaitMaps
from gaits.names import Gait
from gaits.robot import Robot
from gaits.table import JointTable
from sim.mujoco_fleet import MujocoFleetWorld
from sim.robot import LockstepError
from sim.world import World
from snakectl.lockstep import LockstepRig, RigSettings


class FleetLockstep:
    """Robots in lockstep in one world (module doc); a context manager.

    Args:
        robots: the robots' descriptions (different names; the keys are
            ``snake/<name>/...``).
        tables: the joint tables, the same for all.
        maps: the maps, the same for all.
        eds: the drives' EDS, the same for all.
        settings: each robot's rig (its start pose, pose stream, seed, daemon); the same
            rate, body step and MuJoCo world for all (the first robot's world).

    Attributes after entering: ``world`` (the shared MuJoCo world), ``rigs`` (each robot's
    :class:`LockstepRig`, in the order given).

    Raises:
        LockstepError: the robots' rates, body steps or worlds differ, or the world is not
            the rigid-body one.
    """

    def __init__(self, robots: Sequence[Robot], tables: Mapping[Gait, JointTable],
                 maps: GaitMaps, eds: str | os.PathLike[str],
                 settings: Sequence[RigSettings]) -> None:
        if len(robots) != len(settings) or not robots:
            raise LockstepError(f"{len(robots)} robots and {len(settings)} rigs' settings")
        first = settings[0]
        for s in settings:
            if s.robot.world.kind is not World.MUJOCO:
                raise LockstepError(f"world {s.robot.world.kind.value!r}: robots share the "
                                    "rigid-body world (mujoco) only")
            if (s.robot.world != first.robot.world or s.robot.body_every
                    != first.robot.body_every or s.daemon.rate_hz != first.daemon.rate_hz):
                raise LockstepError("the robots of one world need one world, one control "
                                    "rate and one body step")
        self.robots, self.tables, self.maps, self.eds = list(robots), tables, maps, eds
        self.settings = list(settings)
        self.rigs: list[LockstepRig] = []
        self._stack = contextlib.ExitStack()

    def __enter__(self) -> FleetLockstep:
        try:
            starts = [s.robot.start for s in self.settings]
            self.world = MujocoFleetWorld(
                self.robots, [(x, y, math.radians(th)) for x, y, th in starts],
                world=self.settings[0].robot.world.mujoco,
                imu_seeds=[s.robot.seed for s in self.settings])
            for robot, s, body in zip(self.robots, self.settings, self.world.bodies,
                                      strict=True):
                self.rigs.append(self._stack.enter_context(
                    LockstepRig(robot, self.tables, self.maps, self.eds, s, physics=body)))
        except BaseException:
            self._stack.close()
            raise
        return self

    def __exit__(self, *exc: object) -> None:
        self._stack.close()

    @property
    def t_s(self) -> float:
        """The fleet's simulated time (every robot's loop is there)."""
        return self.rigs[0].loop.t_s

    def publish_first_poses(self) -> None:
        for rig in self.rigs:
            rig.publish_first_pose()

    def cycle(self) -> list[CycleRecord]:
        """One control cycle of every robot (module doc); their records, in robot order."""
        steps = [rig.step_daemon() for rig in self.rigs]
        dues = [rig.drives_after(t, h) for rig, (t, h) in zip(self.rigs, steps, strict=True)]
        if dues[0] is not None:
            self.world.step(dues[0], [rig.sim.drives.positions_rad() for rig in self.rigs])
            for rig in self.rigs:
                rig.sim.body_moved()
        for rig, (t, h) in zip(self.rigs, steps, strict=True):
            rig.poses_at(t + h)
        recs = [rig.rec for rig in self.rigs]
        assert all(r is not None for r in recs)
        return [r for r in recs if r is not None]
