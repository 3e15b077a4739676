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
