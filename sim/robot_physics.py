"""Online stepper of the articulated robot: one control period at a time, driven by the
joint angles the drives actually reached.

:func:`sim.dynamics.simulate` integrates a prescribed shape over a whole run; the robot in
the loop knows its shape only one period ahead (the drives' positions after each SYNC).
:class:`RobotPhysics` keeps the group state (pose, ξ, μ) and advances it with the same step
(:func:`sim.dynamics.step`, :func:`sim.dynamics.advance_pose`). The chain is placed on the
ground as in :class:`sim.sources.ChainSource`; the material velocities are the backward
difference of the chain points over the period (all the stepper knows). It implements
:class:`sim.world.BodyWorld` (the ``articulated`` world), as the rigid-body world does.
"""

from __future__ import annotations

import math

import numpy as np

from gaits.robot import Robot
from sim.body import Body, prepare
from sim.dynamics import Model, advance_pose, initial_state, step
from sim.errors import SimulationError
from sim.sources import contact_weight, ground_chain, link_samples


class RobotPhysics:
    """The articulated robot on flat ground (see the module doc).

    Args:
        robot: the robot description (links, joints).
        model: density, friction; quasi-static or not.
        pose0: start pose of the body frame (x_mm, y_mm, θ_rad).
        q0_rad: joint angles at the start.
        samples_per_link: friction samples per link (as :class:`sim.sources.ChainSource`).
    """

    def __init__(self, robot: Robot, model: Model | None = None,
                 pose0: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 q0_rad: np.ndarray | None = None, samples_per_link: int = 6) -> None:
        if samples_per_link < 1:
            raise SimulationError(f"samples_per_link = {samples_per_link}: need at least 1")
        self.robot = robot
        self.model = model or Model()
        k = samples_per_link
        self._frac = (np.arange(k) + 0.5) / k
        self._length = np.full(robot.link_count * k, robot.link_length_mm / k)
        self.t_s = 0.0
        self.pose = np.asarray(pose0, dtype=float).copy()
        q = np.zeros(robot.joint_count) if q0_rad is None else np.asarray(q0_rad, float)
        self.q_rad = q.copy()
        self._pts, h, tangent = self._samples(q)
        still = Body(self._length, self._pts, tangent, np.zeros_like(self._pts),
                     contact_weight(h))
        # at rest: zero momentum with friction, as a robot standing still
        self.xi, self.mu = initial_state(prepare(still), self.model,
                                         None if self.model.quasi_static else np.zeros(3))
        self.newton_max = 0

    def _samples(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return link_samples(ground_chain(q, self.robot), self._frac)

    def step(self, dt_s: float, q_rad: np.ndarray) -> np.ndarray:
        """Advance by ``dt_s`` to the joint angles ``q_rad`` reached at its end; the new
        pose (x_mm, y_mm, θ_rad) of the body frame."""
        if not dt_s > 0.0:
            raise SimulationError(f"dt_s = {dt_s!r}: must be > 0")
        q = np.asarray(q_rad, dtype=float)
        pts, h, tangent = self._samples(q)
        body = Body(self._length, pts, tangent, (pts - self._pts) / dt_s, contact_weight(h))
        xi_new, mu_new, it = step(prepare(body), self.model, dt_s, self.xi, self.mu)
        self.newton_max = max(self.newton_max, it)
        self.pose = advance_pose(self.pose, dt_s, self.xi, xi_new)
        self.xi, self.mu, self._pts, self.q_rad = xi_new, mu_new, pts, q.copy()
        self.t_s += dt_s
        return self.pose

    @property
    def pose_mm_deg(self) -> tuple[float, float, float]:
        """The pose as the pose stream carries it: x_mm, y_mm, θ in degrees."""
        return float(self.pose[0]), float(self.pose[1]), math.degrees(float(self.pose[2]))

    def joints_reached_rad(self) -> np.ndarray | None:
        """None: the joints are where the drives put them (ideal servos)."""
        return None

    def links_xy_mm(self) -> np.ndarray:
        """The 14 chain points (tail end, 12 joints, head end) in the world, ground plane."""
        gc = ground_chain(self.q_rad, self.robot)
        x, y, th = self.pose
        c, s = math.cos(th), math.sin(th)
        p = gc.points_mm
        return np.column_stack([x + c * p[:, 0] - s * p[:, 1], y + s * p[:, 0] + c * p[:, 1]])

