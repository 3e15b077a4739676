"""The alcove scenario: a dead-end alcove 1000 mm wide off an 800 mm corridor, which the
robot must turn round in. Its map loads with the geometry it is drawn with; the body can
turn round in the alcove and not in the corridor; a plan exists, and it turns inside the
alcove with the gait whose swept circle fits there."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gaits.names import Gait
from planner.footprint import BodyChecker, Footprint
from planner.pipeline import PlannerConfig, check_waypoints, plan_route
from planner.seed import SeedPath
from snakectl.config import REPO_ROOT
from snakectl.mapfiles import load_gait_maps, load_scenario

CREATED = "2026-01-01T00:00:00+00:00"
ALCOVE_X_MM = (4700.0, 6200.0)  # mouth to dead end
ALCOVE_Y_MM = (1000.0, 2000.0)


@pytest.fixture(scope="module")
def world_maps():
    return load_gait_maps(REPO_ROOT / "maps" / "mujoco.json")


@pytest.fixture(scope="module")
def alcove():
    return load_scenario("alcove")


def _free_width_mm(grid, x_mm: float) -> float:
    """The free run of cells across y through x = x_mm that holds y = 1500 mm."""
    ix = math.floor(x_mm / grid.resolution_mm)
    col = ~grid.blocked[:, ix]
    iy = math.floor(1500.0 / grid.resolution_mm)
    lo, hi = iy, iy
    while col[lo - 1]:
        lo -= 1
    while col[hi + 1]:
        hi += 1
    return (hi - lo + 1) * grid.resolution_mm


def test_alcove_map_loads_with_its_drawn_geometry(alcove, robot):
    sc, grid = alcove
    assert sc.name == "alcove" and grid.resolution_mm == 25.0
    assert _free_width_mm(grid, 4000.0) == 800.0  # the corridor
    assert _free_width_mm(grid, 5400.0) == 1000.0  # the alcove: 1.25 body lengths
    ix_end = math.floor(ALCOVE_X_MM[1] / grid.resolution_mm)
    assert grid.blocked[math.floor(1500.0 / 25.0), ix_end]  # the dead end
    # the start is inside the alcove facing the dead end, the goal back in the room
    assert ALCOVE_X_MM[0] + 0.5 * robot.body_length_mm <= sc.start[0] < ALCOVE_X_MM[1]
    assert sc.start[2] == 0.0 and sc.goal[0] < 2900.0


def test_the_body_turns_round_in_the_alcove_and_not_in_the_corridor(alcove, robot):
    _, grid = alcove
    checker = BodyChecker(grid, Footprint.from_robot(robot))
    half_turns = [(0.0, 90.0), (90.0, 180.0)]
    assert all(checker.turn_free(5450.0, 1500.0, a, b) for a, b in half_turns)
    for x in np.arange(3300.0, 4700.0, 100.0):
        assert not all(checker.turn_free(x, 1500.0, a, b) for a, b in half_turns)
    # the free circle at the alcove's centre: between Turn-in-Place's swept circle (407 mm)
    # and frequency turning's (491 mm); 500 mm less at most a cell's diagonal
    assert 407.0 < checker.clearance_mm(5450.0, 1500.0) < 491.0


def _turns(plan):
    return [w for w in plan.waypoints[1:] if w.gait != Gait.RECTILINEAR]


@pytest.mark.parametrize(("gaits", "turns_with"), [
    ((Gait.TIP, Gait.RECTILINEAR), Gait.TIP),
    ((Gait.RECTILINEAR, Gait.CMU_TURN), Gait.CMU_TURN),
    # frequency turning is the faster, but its 491 mm circle does not fit: Turn-in-Place
    ((Gait.TIP, Gait.RECTILINEAR, Gait.FREQUENCY_TURNING), Gait.TIP),
])
def test_a_plan_turns_round_inside_the_alcove_and_reaches_the_room(alcove, robot, world_maps,
                                                                     gaits, turns_with):
    sc, grid = alcove
    result = plan_route(grid, robot, world_maps, sc.start, sc.goal, CREATED,
                        PlannerConfig(gaits=gaits))
    plan = result.plan
    assert check_waypoints(plan.waypoints, BodyChecker(grid, Footprint.from_robot(robot))) == []
    end = plan.waypoints[-1]
    assert math.hypot(end.x_mm - sc.goal[0], end.y_mm - sc.goal[1]) <= 100.0
    turns = _turns(plan)
    assert {w.gait for w in turns} == {turns_with}
    # the heading comes round by 180° at a spot inside the alcove
    first_out = next(i for i, w in enumerate(plan.waypoints)
                     if abs((w.theta_deg - sc.start[2] + 180) % 360 - 180) > 150)
    w = plan.waypoints[first_out]
    assert w.gait == turns_with
    assert ALCOVE_X_MM[0] < w.x_mm < ALCOVE_X_MM[1]
    assert ALCOVE_Y_MM[0] < w.y_mm < ALCOVE_Y_MM[1]


def test_seed_polyline_keeps_a_reversal_on_one_line():
    """Out along a line and back along it: the far end is a corner (the turn round there),
    though the three points are collinear."""
    poses = np.array([[0, 0, 0], [100, 0, 0], [200, 0, 0], [200, 0, 90], [200, 0, 180],
                      [100, 0, 180], [-300, 0, 180]], dtype=float)
    np.testing.assert_array_equal(SeedPath(poses).vertices(), [[0, 0], [200, 0], [-300, 0]])
    straight = np.array([[0, 0, 0], [100, 0, 0], [200, 0, 0]], dtype=float)
    np.testing.assert_array_equal(SeedPath(straight).vertices(), [[0, 0], [200, 0]])
