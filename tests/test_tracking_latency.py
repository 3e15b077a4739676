"""The tracker in closed loop with the gait engine's command latency (planner.closed_loop):
the crawl's limit cycle of the old set-up is reproduced, and the defaults track without one.

The robot is kinematic (maps/articulated.json) with the bend response measured on the
articulated robot; the lockstep scenario is the expensive check of the same figures."""

from __future__ import annotations

import dataclasses

import pytest

import gaits.registry as registry
from planner.closed_loop import ARTICULATED_BEND, arc_plan, figures, run_closed_loop
from planner.tracker import TrackerGains
from snakectl.config import REPO_ROOT
from snakectl.mapfiles import load_gait_maps

MAPS = load_gait_maps(REPO_ROOT / "maps" / "articulated.json")
SETTLE_S = 60.0
#: "bang-bang": the κ the robot runs swings across ±10 % of its limit this often or more
BANG_BANG_PER_MIN = 3.0


def _run(robot, kappa, gains=None, start=(0.0, 30.0, 5.0)):
    plan = arc_plan(MAPS, robot, kappa, 320.0)
    run = run_closed_loop(plan, MAPS, robot, gains, start=start, duration_s=300.0,
                          pose_noise=(1.0, 0.2), bend=ARTICULATED_BEND, seed=3)
    return figures(run, plan, settle_s=SETTLE_S)


def test_old_gains_with_boundary_switching_make_a_limit_cycle(robot, monkeypatch):
    """Known answer from the lockstep scenario: paper-style gains, κ changing only at cycle
    boundaries — κ saturates, changing sign ~5 times a minute, heading swinging ±10–20°."""
    rl = registry.GAITS["rectilinear"]
    monkeypatch.setitem(registry.GAITS, "rectilinear",
                        dataclasses.replace(rl, retune_blend_s=None))
    f = _run(robot, 0.0, TrackerGains(k_theta_rl=0.2, k_y_rl=0.016))
    assert f.sign_changes_per_min >= BANG_BANG_PER_MIN
    assert f.saturated_fraction > 0.3
    assert f.heading_error_max_deg > 7.0


@pytest.mark.parametrize("kappa, heading_deg, lateral_mm", [
    (0.0, 1.5, 20.0),  # straight: 1.4° and 10 mm measured
    # curved (R = 1.4 m, 70 % of the crawl's turn; at the limit it turns 1.0 deg/s):
    # 1.8° and 19 mm measured (the bend's 22 mm offset)
    (7e-4, 3.0, 40.0),
])
def test_defaults_track_a_crawl_without_a_limit_cycle(robot, kappa, heading_deg, lateral_mm):
    f = _run(robot, kappa)
    assert f.heading_error_max_deg < heading_deg
    assert f.lateral_error_max_mm < lateral_mm
    assert f.sign_changes_per_min < BANG_BANG_PER_MIN
    assert f.saturated_fraction == 0.0


def test_default_gains_are_derived_for_the_robots_speeds():
    """The defaults are the derivation's at the robot's own maps: the crawl speed
    Φ^RL_x(0) and the Turn-in-Place period of maps/articulated.json."""
    derived = TrackerGains.for_speed(float(MAPS.rectilinear.evaluate(0.0)[0]),
                                     MAPS.tip.period_s)
    d = TrackerGains()
    assert d.k_theta_rl == pytest.approx(derived.k_theta_rl, rel=0.02)
    assert d.k_y_rl == pytest.approx(derived.k_y_rl, rel=0.04)
    assert d.k_theta_tip == pytest.approx(derived.k_theta_tip, rel=1e-9)
    # critically damped: s² + k_θ s + k_y v, discriminant zero (k_y in rad)
    import math
    v = float(MAPS.rectilinear.evaluate(0.0)[0])
    assert derived.k_theta_rl ** 2 == pytest.approx(4.0 * math.radians(derived.k_y_rl) * v)


def test_an_offset_start_converges_at_the_new_speed(robot):
    """From 120 mm to the side and 10° off the line, the crawl at the robot's speed settles
    onto its reference within a few distance constants, without a limit cycle: lateral
    error under 9 mm and heading under 1.5° after 150 s (≈ 2.8 m of crawl). (Gains derived
    for a 4 mm/s crawl leave 10.7 mm there: too slow for this speed.)"""
    plan = arc_plan(MAPS, robot, 0.0, 320.0)
    run = run_closed_loop(plan, MAPS, robot, None, start=(0.0, 120.0, 10.0), duration_s=300.0,
                          pose_noise=(1.0, 0.2), bend=ARTICULATED_BEND, seed=3)
    f = figures(run, plan, settle_s=150.0)
    assert f.lateral_error_max_mm < 9.0
    assert f.heading_error_max_deg < 1.5
    assert f.sign_changes_per_min < BANG_BANG_PER_MIN
    early = figures(run, plan, settle_s=0.0)
    assert early.lateral_error_max_mm > 100.0  # it did start off the line
