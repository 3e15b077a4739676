"""The one place the simulated robot is built: drives on a CAN bus, the body, the pose stream.

``snakectl sim robot`` (its own process, wall clock) and the lockstep scenario runner
(one process, simulated clock) both build it here. What differs is what they hand in:
the bus, the clock (``None``: the drives run on their own thread on the wall clock), the
function that publishes a pose, the start pose, the world the body moves in (the
articulated shape-centric model, :class:`~sim.robot_physics.RobotPhysics`, or the
rigid-body world, :class:`~sim.mujoco_world.MujocoWorld`: the same interface).

:class:`SimRobotAssembly` is a context manager: entering starts the drives (boot-up on the
bus; with no clock, their own thread), leaving stops and disconnects them. The publisher
and the bus's other end belong to the caller.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from drivers import messages as m
from gaits.robot import Robot
from sim.drives import SimDriveSet
from sim.dynamics import Model
from sim.robot import PoseStreamConfig, SimRobot
from sim.robot_physics import RobotPhysics

if TYPE_CHECKING:
    import can


@dataclass(frozen=True)
class SimRobotConfig:
    """The simulated robot's settings: start pose (mm, mm, deg), body model, pose stream,
    seed of the drives' noise, how many control cycles one body step covers, and the world
    the body moves in: ``world`` None is the shape-centric model (``model``), a
    :class:`sim.mujoco_world.WorldConfig` the rigid-body world."""

    start: tuple[float, float, float] = (0.0, 0.0, 0.0)
    model: Model = field(default_factory=Model)
    pose: PoseStreamConfig = field(default_factory=PoseStreamConfig)
    seed: int = 0
    body_every: int = 1
    world: Any = None


class SimRobotAssembly:
    """Drives, body and pose stream of the simulated robot (see the module doc).

    Attributes (after entering): ``drives``, ``physics``, ``robot`` (the
    :class:`~sim.robot.SimRobot`).
    """

    def __init__(self, robot: Robot, bus: can.BusABC, eds: str | os.PathLike[str],
                 publish: Callable[[m.Pose], None], config: SimRobotConfig | None = None, *,
                 clock: Callable[[], float] | None = None) -> None:
        self.description = robot
        self.config = config or SimRobotConfig()
        c = self.config
        kw = {"clock": clock} if clock is not None else {}
        self.drives = SimDriveSet(bus, robot, eds, seed=c.seed, **kw)
        self._wall = clock is None
        x, y, th = c.start
        pose0 = (x, y, math.radians(th))
        if c.world is not None:
            from sim.mujoco_world import MujocoWorld

            self.physics: Any = MujocoWorld(robot, c.world, pose0, self.drives.positions_rad())
        else:
            self.physics = RobotPhysics(robot, c.model, pose0, self.drives.positions_rad())
        self.robot = SimRobot(self.drives, self.physics, publish, c.pose, c.body_every)

    def __enter__(self) -> SimRobotAssembly:
        self.drives.start()
        if self._wall:
            self.drives.run()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self.robot.stop()
        self.drives.close()
