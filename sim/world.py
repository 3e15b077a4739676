"""The world a simulated body moves in: one vocabulary, the settings, and what every world
offers the simulated robot.

:class:`World` names every body model of the project, on the command line (``--world``,
``--model``, ``--models``), in configuration and in the maps' ``body_model``:

- ``continuous``: the gait's own body curve on the shape-centric model (gait runs and sweeps
  only: it has no joints for drives to move);
- ``articulated``: the 13-link chain on the shape-centric model
  (:class:`sim.robot_physics.RobotPhysics`); ``shape``, its name for ``--world`` before,
  is still accepted with a :class:`DeprecationWarning`;
- ``mujoco``: the 13 rigid links with Coulomb contact (:class:`sim.mujoco_world.MujocoWorld`),
  the default everywhere (:data:`DEFAULT_WORLD`).

:class:`BodyWorld` is the interface the simulated robot (:class:`sim.robot.SimRobot`) moves
a body through; both bodies of the simulated robot implement it.
:class:`sim.assembly.WorldSettings` says which one and with what parameters. This module
imports nothing heavy: the command line's options are parsed with it.
"""

from __future__ import annotations

import warnings
from enum import StrEnum
from typing import TYPE_CHECKING, Protocol, runtime_checkable

from gaits.errors import ConfigError

if TYPE_CHECKING:
    import numpy as np


class World(StrEnum):
    """A body model (module doc). Compares equal to its value: ``World.MUJOCO == "mujoco"``."""

    CONTINUOUS = "continuous"
    ARTICULATED = "articulated"
    MUJOCO = "mujoco"

    @classmethod
    def parse(cls, value: str, what: str = "world") -> World:
        """The world named ``value``; a renamed value (:data:`RENAMED`) warns
        (:class:`DeprecationWarning`) naming the new one.

        Raises:
            ConfigError: an unknown name (naming the known ones).
        """
        if isinstance(value, cls):
            return value
        new = RENAMED.get(value)
        if new is not None:
            warnings.warn(f"{what} {value!r} is renamed {new.value!r}; {value!r} will be "
                          "refused in a later release", DeprecationWarning, stacklevel=2)
            return new
        try:
            return cls(value)
        except ValueError:
            raise ConfigError(what, value, "unknown; known: "
                              + ", ".join(w.value for w in cls)) from None


#: names given up, and what they are now (accepted with a DeprecationWarning)
RENAMED: dict[str, World] = {"shape": World.ARTICULATED}
#: the worlds the simulated robot can move in (the continuous curve has no joints)
ROBOT_WORLDS: tuple[World, ...] = (World.MUJOCO, World.ARTICULATED)
#: the world everything runs in unless told: the rigid-body one
DEFAULT_WORLD = World.MUJOCO


@runtime_checkable
class BodyWorld(Protocol):
    """A body the simulated robot moves by the joint angles its drives reached.

    ``pose`` is the body frame (x_mm, y_mm, θ_rad), ``xi`` its body velocity (mm/s, mm/s,
    rad/s), ``newton_max`` the most solver iterations any step took.
    """

    @property
    def t_s(self) -> float: ...

    @property
    def pose(self) -> np.ndarray: ...

    @property
    def xi(self) -> np.ndarray: ...

    @property
    def q_rad(self) -> np.ndarray: ...

    @property
    def newton_max(self) -> int: ...

    @property
    def pose_mm_deg(self) -> tuple[float, float, float]: ...

    def step(self, dt_s: float, q_rad: np.ndarray) -> np.ndarray:
        """Advance by ``dt_s`` to the joint angles ``q_rad`` reached at its end; the pose."""
        ...

    def links_xy_mm(self) -> np.ndarray:
        """The 14 chain points (tail end, 12 joints, head end) in the ground plane, mm."""
        ...

    def joints_reached_rad(self) -> np.ndarray | None:
        """What the joints' encoders read after the last step, where the joints have a
        servo of their own that may lag or stall (the drives then report it); None where
        the joints are wherever the drives put them."""
        ...
