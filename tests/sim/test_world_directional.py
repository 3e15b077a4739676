"""Backward axial friction above forward in the rigid-body world
(``backward_friction_ratio``, sim/directional_friction.py): a straight body pushed along
itself holds or slides at the two static frictions the ratio sets, slides backward as it
slides forward once pushed past each by as much, feels no extra friction at rest, and the
same world gives the same run bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from gaits.errors import ConfigError, GaitParameterError
from sim.directional_friction import DirectionalFriction
from sim.mujoco_world import MujocoWorld, WorldConfig
from sim.runs import RunConfig, run_gait
from snakectl.config import load_robot

ROBOT = load_robot()
WEIGHT_N = 2.4 * 9.81
MU = 0.3  # the world's forward (axial) coefficient


def _pushed(ratio: float, push: float, seconds: float = 0.3) -> float:
    """How far (mm, + forwards) a straight body moves in ``seconds`` pushed along itself
    (towards its head, + ) with ``push`` times its weight, spread over its links; the push
    rises over the first 50 ms, as a load does (a load stepped onto a contact at rest
    meets the forward coefficient for its first substep: it has no force yet to go by)."""
    w = MujocoWorld(ROBOT, WorldConfig(mu_axial=MU, backward_friction_ratio=ratio))
    x0 = float(w.pose[0])  # pose0 θ = 0: the body's forward is the world's +x
    for k in range(round(seconds / 0.005)):
        rise = min(1.0, k / 10)
        w.data.xfrc_applied[w._bodies, 0] = rise * push * WEIGHT_N / ROBOT.link_count
        w.step(0.005, np.zeros(12))
    return float(w.pose[0]) - x0


def test_the_factor_is_one_forward_or_at_rest_and_the_ratio_backward() -> None:
    d = DirectionalFriction(4.0)
    f = d.axial_factor(np.array([-1.0, 0.04, 0.1, 0.5, 2.0, 0.0, 0.0, 0.0]),
                       np.array([1.0, 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 0.0]),
                       np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0, -0.01]))
    # held back from forward / at rest (4 % of the limit) / a little / half the forward
    # limit / beyond it; in the air: moving forward, still, backward
    assert f[[0, 1, 5, 6]].tolist() == [1.0, 1.0, 1.0, 1.0]
    assert 1.0 < f[2] < 4.0
    assert f[3] == f[4] == f[7] == 4.0


@pytest.mark.mujoco
@pytest.mark.parametrize("ratio", [3.0, 6.0])
def test_a_body_holds_and_slides_at_the_two_static_frictions_the_ratio_sets(
        ratio: float) -> None:
    """Forward it slides past μ·W and holds below; backward it holds up to ratio·μ·W."""
    assert _pushed(ratio, 1.2 * MU) > 10.0  # forward past μ: 0.06 g for 0.3 s, ~24 mm
    assert abs(_pushed(ratio, 0.8 * MU)) < 0.5
    assert abs(_pushed(ratio, -0.8 * ratio * MU)) < 1.0  # held back at 0.8 of ratio·μ
    assert _pushed(ratio, -1.2 * ratio * MU) < -10.0  # past it: it slides
    assert _pushed(1.0, -0.8 * ratio * MU) < -50.0  # a symmetric floor lets it go


@pytest.mark.mujoco
def test_backward_it_slides_as_forward_past_each_friction_by_as_much() -> None:
    """Pushed 0.3 W past its friction either way, the body slides (x = a t²/2, a = 0.3 g:
    once the push has risen) as far forward at μ as backward at 3μ: the sliding friction is in the
    ratio too. (MuJoCo's contacts hop a fast-sliding body, the relaxation of its convex
    model, which costs the forward slide 2 % of the free-body answer.)"""
    free = 0.5 * 0.3 * 9.81 * 0.3**2 * 1e3  # 132 mm, less ~7 mm while the push rises
    forward = _pushed(3.0, MU + 0.3)
    backward = _pushed(3.0, -(3.0 * MU + 0.3))
    assert forward == pytest.approx(_pushed(1.0, MU + 0.3), rel=0.1)  # as if symmetric
    assert forward == pytest.approx(free, rel=0.3)
    assert -backward == pytest.approx(forward, rel=0.15)


@pytest.mark.mujoco
def test_no_extra_friction_at_rest_or_sliding_forward() -> None:
    """A body at rest, or pushed forwards, runs as on the symmetric floor (to the rounding:
    settling on the floor, a contact now and then holds a link back with a few per cent of
    the forward friction, and its coefficient moves by a part in 10⁸)."""
    for push in (0.0, 0.6):
        runs = []
        for ratio in (1.0, 6.0):
            w = MujocoWorld(ROBOT, WorldConfig(backward_friction_ratio=ratio))
            w.data.xfrc_applied[w._bodies, 0] = push * WEIGHT_N / ROBOT.link_count
            for _ in range(20):
                w.step(0.005, np.zeros(12))
            runs.append(w.data.qpos.copy())
            assert (w.model.pair_friction[:, 0] == MU).all()
        assert np.allclose(runs[0], runs[1], rtol=0.0, atol=1e-9)  # m, rad: to a nanometre


@pytest.mark.mujoco
def test_the_same_world_gives_the_same_run_bit_for_bit() -> None:
    world = WorldConfig(backward_friction_ratio=4.0, patch_size_mm=100.0)

    def run(w: WorldConfig) -> np.ndarray:
        cfg = RunConfig(world=w, steps_per_cycle=100)
        return run_gait("tip", 120.0, ROBOT, "mujoco", 1, cfg).trajectory.pose

    a, b = run(world), run(world)
    assert np.array_equal(a, b)
    assert np.abs(run(world.replace(backward_friction_ratio=1.0))[-1, :2] - a[-1, :2]).max() > 0.05


def test_a_ratio_below_one_or_with_the_pyramidal_cone_is_refused() -> None:
    with pytest.raises(GaitParameterError, match="backward_friction_ratio"):
        WorldConfig(backward_friction_ratio=0.5)
    with pytest.raises(ConfigError, match="elliptic"):
        WorldConfig(backward_friction_ratio=2.0, cone="pyramidal")
    assert WorldConfig().directional is None  # the default world: symmetric
