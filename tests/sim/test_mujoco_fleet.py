"""Several robots in one MuJoCo model (sim/mujoco_fleet.py): bodies that meet touch and
stop each other; bodies apart move as each would alone."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from sim.body_distance import body_distance_mm
from sim.errors import SimulationError
from sim.mujoco_fleet import MujocoFleetWorld, fleet_mjcf
from sim.mujoco_world import MujocoWorld, WorldConfig
from snakectl.config import load_robot

pytestmark = pytest.mark.mujoco

ROBOT = load_robot()
A, B = (dataclasses.replace(ROBOT, name=n) for n in ("alpha", "beta"))
W = ROBOT.body_width_mm


def _shove(world_model, data, joint: str, vy_m_s: float) -> None:
    """Set the free joint ``joint`` sliding sideways (+y) at ``vy_m_s``."""
    import mujoco

    j = mujoco.mj_name2id(world_model, mujoco.mjtObj.mjOBJ_JOINT, joint)
    data.qvel[world_model.jnt_dofadr[j] + 1] = vy_m_s


def test_two_bodies_driven_into_each_other_touch_and_stop() -> None:
    """Beta, 100 mm beside alpha, slides sideways into it at 1 m/s. Alone it would slide
    v²/(2 μ g) = 170 mm (through where alpha lies); with alpha there the two bodies touch,
    alpha is pushed, beta stops short, and neither passes into the other by more than the
    contact's give."""
    v, mu, g = 1.0, WorldConfig().mu_lateral, 9.81
    alone = MujocoWorld(B, pose0=(0.0, 160.0, 0.0))
    _shove(alone.model, alone.data, "root", -v)
    fleet = MujocoFleetWorld([A, B], [(0.0, 0.0, 0.0), (0.0, 160.0, 0.0)])
    a, b = fleet.bodies
    _shove(fleet.model, fleet.data, "beta/root", -v)
    closest, touched, force = math.inf, set(), 0.0
    for _ in range(50):  # 1 s
        alone.step(0.02, alone.q_cmd)
        fleet.step(0.02, [a.q_cmd, b.q_cmd])
        closest = min(closest, body_distance_mm(a.links_xy_mm(), b.links_xy_mm(), W))
        touched |= set(fleet.robot_contacts())
        force = max(force, fleet.robot_contact_force_n())
    slide_alone = 160.0 - alone.pose[1]
    assert slide_alone == pytest.approx(1e3 * v * v / (2 * mu * g), rel=0.15)  # ≈ 170 mm
    assert touched == {("alpha", "beta")} and force > 0.0
    assert 160.0 - b.pose[1] < slide_alone - 50.0  # stopped by alpha
    assert a.pose[1] < -5.0  # alpha pushed away
    assert closest > -3.0  # no passing through: the contact's give only


def test_bodies_apart_move_as_each_alone() -> None:
    """Two robots 2 m apart, each driven by its own joint angles (a lateral wave), move as
    each does in a world of its own: to the solver's tolerance (one solve holds both
    bodies' contacts; at the world's default 1e-5 it stops 0.7 mm from the one-robot run
    over the 27 mm travelled, at 1e-8 within a micrometre)."""
    def q(t: float, phase: float) -> np.ndarray:
        k = np.arange(12)
        return np.where(k % 2 == 0, 0.5 * np.sin(2 * math.pi * 0.5 * t - 0.8 * k + phase), 0.0)

    tight = WorldConfig(tolerance=1e-8, iterations=100)
    starts = [(0.0, 0.0, 0.0), (0.0, 2000.0, 1.0)]
    solos = [MujocoWorld(r, tight, pose0=p) for r, p in zip((A, B), starts, strict=True)]
    fleet = MujocoFleetWorld([A, B], starts, world=tight)
    for i in range(1, 101):  # 2 s
        t = 0.02 * i
        qs = [q(t, 0.0), q(t, 1.0)]
        fleet.step(0.02, qs)
        for w, qq in zip(solos, qs, strict=True):
            w.step(0.02, qq)
    assert not fleet.robot_contacts()
    for w, v, p in zip(solos, fleet.bodies, starts, strict=True):
        assert np.linalg.norm(w.pose[:2] - np.array(v.pose[:2])) < 1e-3  # mm
        assert abs(w.pose[2] - v.pose[2]) < 1e-6
        assert np.abs(w.links_xy_mm() - v.links_xy_mm()).max() < 1e-3
        assert np.linalg.norm(w.pose[:2] - np.array(p[:2])) > 5.0  # and it did move


def test_contracts() -> None:
    with pytest.raises(SimulationError, match="each must be different"):
        fleet_mjcf([A, A], WorldConfig())
    with pytest.raises(SimulationError, match="start touching"):
        MujocoFleetWorld([A, B], [(0.0, 0.0, 0.0), (0.0, 30.0, 0.0)])
    with pytest.raises(SimulationError, match="start poses"):
        MujocoFleetWorld([A, B], [(0.0, 0.0, 0.0)])
    fleet = MujocoFleetWorld([A, B], [(0.0, 0.0, 0.0), (0.0, 500.0, 0.0)])
    with pytest.raises(SimulationError, match="shares its MuJoCo model"):
        fleet.bodies[0].step(0.02, np.zeros(12))  # one body alone cannot step the world
    with pytest.raises(SimulationError, match="2 robots"):
        fleet.step(0.02, [np.zeros(12)])
    # the one-robot world is unchanged: its capsules touch nothing but the floor
    xml = fleet_mjcf([A, B], WorldConfig())
    assert 'name="alpha/link0_l"' in xml and 'contype="1" conaffinity="2"' in xml
