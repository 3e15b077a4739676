"""Gait runs in the rigid-body world (:mod:`sim.mujoco_world`): the ``mujoco`` body model
of :mod:`sim.runs`.

The joints are those the articulated model is driven by — the gait's chain variant fitted
at ``fit_phases`` instants, passed through ``RunConfig.servo`` (the joint smoother's steady
command by default on the command line) and splined periodically. The world starts with
the body at rest at the first instant's joints, settled on the ground, and is then moved
one step of the run's grid (``period / steps_per_cycle``) at a time, each step
interpolating the servos' set point (:meth:`MujocoWorld.step`); inside a step the world
integrates with its own time step.

The trajectory has the shape of the other models' (:class:`sim.dynamics.Trajectory`):
poses of the body frame at the grid times, ξ at each grid time as the SE(2) logarithm of
the motion of the step that ends there over its length, no momentum (the world keeps its
own state), and ``newton_max`` the most solver iterations any world step took.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from gaits.robot import Robot
from sim.dynamics import Trajectory
from sim.errors import SimulationError
from sim.mujoco_world import MujocoWorld, WorldConfig


def simulate_joints(robot: Robot, world: WorldConfig, joints_at: Callable[[float], np.ndarray],
                    duration_s: float, step_s: float,
                    on_step: Callable[[MujocoWorld], None] | None = None) -> Trajectory:
    """Drive the world by ``joints_at(t)`` for ``duration_s`` in steps of ``step_s``
    (``on_step(world)`` after each, e.g. to read its contact forces)."""
    n = round(duration_s / step_s)
    if n < 1:
        raise SimulationError(f"duration_s = {duration_s}: shorter than a step ({step_s} s)")
    h = duration_s / n
    w = MujocoWorld(robot, world, q0_rad=joints_at(0.0))
    ts = h * np.arange(n + 1)
    poses = np.empty((n + 1, 3))
    xis = np.zeros((n + 1, 3))
    poses[0] = w.pose
    for k in range(1, n + 1):
        poses[k] = w.step(h, joints_at(float(ts[k])))
        xis[k] = w.xi
        if on_step is not None:
            on_step(w)
    xis[0] = xis[1]  # ξ at t_k: the twist of the step ending there; at t = 0 the first step's
    return Trajectory(ts, poses, xis, np.zeros_like(xis), w.newton_max)


def retune_tilt_deg(robot: Robot, world: WorldConfig, shape: Callable[[float, Robot], Any],
                    period_s: float, seed: int, duration_s: float = 80.0,
                    kappas: int = 7) -> float:
    """Drive the Rectilinear chain variant ``shape(κ, robot)`` through a random sequence of
    curvatures — each of ``kappas`` values over the gait's range, held 1.25–4 s, blended in
    at the running phase over the gait's retune blend time (a raised-cosine blend of the two
    fitted cycles; the engine blends its tables by a smoothstep over the same time), as
    when the tracker changes κ — and return the largest side tilt of any link (deg,
    :attr:`MujocoWorld.side_tilt_deg`; 180 when the body rolled over)."""
    import math

    from gaits import rectilinear
    from gaits.registry import get_gait
    from sim.runs import fitted_joints
    from sim.sources import sampled_joints

    spec = get_gait(rectilinear.NAME)
    values = np.linspace(-spec.limit, spec.limit, kappas)
    cycles = []
    for k in values:
        p = rectilinear.with_period(shape(float(k), robot), period_s)
        cycles.append(sampled_joints(*fitted_joints(spec.name, p, robot, 100), period_s))
    blend = spec.retune_blend_s or 1.25
    rng = np.random.default_rng(seed)
    starts, which, t = [], [], 0.0
    while t < duration_s:
        starts.append(t)
        which.append(int(rng.integers(kappas)))
        t += float(rng.uniform(1.25, 4.0))
    st = np.array(starts)

    def joints_at(tt: float) -> np.ndarray:
        i = int(np.searchsorted(st, tt, side="right") - 1)
        if i <= 0:
            return cycles[which[0]](tt)
        s = 0.5 - 0.5 * math.cos(math.pi * min((tt - st[i]) / blend, 1.0))
        return (1 - s) * cycles[which[i - 1]](tt) + s * cycles[which[i]](tt)

    tilt: list[float] = []
    simulate_joints(robot, world, joints_at, duration_s, period_s / 200,
                    lambda w: tilt.append(w.side_tilt_deg))
    return max(tilt)


def world_parameters(world: WorldConfig) -> dict[str, Any]:
    """What a run or a map in this world came from, for its file."""
    from sim.mujoco_world import mujoco_version

    return {"world": world.as_mapping(), "mujoco_version": mujoco_version(),
            "integrator": f"MuJoCo implicitfast, {world.timestep_s * 1e3:g} ms, "
            f"{world.cone} cone, {world.solver} solver"}
