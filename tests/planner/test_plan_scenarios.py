"""The whole planner on the three scenarios and on random maps: every waypoint (and every turn
and crawl between waypoints) collision-free by an independent checker, the last waypoint
within 100 mm of the goal; closed-loop tracking on a unicycle driven by the maps, with a
bias and noise, reaches every goal without collision; clear errors for impossible tasks."""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest

from gaits.errors import SnakectlError
from gaits.names import MAPPED_GAITS
from planner.errors import GoalInCollision, GoalUnreachable, StartInCollision
from planner.kinematic import body_velocity, step_pose
from planner.pipeline import PlanResult, plan_route
from planner.plan import decode_plan, encode_plan
from planner.refine import least_drift_rate
from planner.tracker import track
from planner.world import OccupancyGrid
from snakectl.mapfiles import load_gait_maps, load_scenario
from tests.support import PAPER_MAPS
from tests.support.plan_checks import RectangleChecker, steps_beyond_maps

CREATED = "2026-01-01T00:00:00+00:00"
SCENARIOS = ("rooms", "corridor", "clutter")
# one worker plans the three scenarios once (pytest-xdist, --dist loadgroup)
pytestmark = pytest.mark.xdist_group("plan_scenarios")


@pytest.fixture(scope="module")
def maps():
    # the paper's Gazebo maps (this module's biases and noise are sized to their 36 mm/s and
    # 4.7 deg/s; the robot's own maps are planned and run by tests/snakectl/test_scenario.py)
    return load_gait_maps(PAPER_MAPS)


@pytest.fixture(scope="module")
def planned(robot, maps) -> dict[str, tuple]:
    out = {}
    for name in SCENARIOS:
        sc, grid = load_scenario(name)
        out[name] = (sc, grid, plan_route(grid, robot, maps, sc.start, sc.goal, CREATED))
    return out


def assert_sound(grid: OccupancyGrid, result: PlanResult, goal: tuple[float, float],
                 maps) -> None:
    rc = RectangleChecker(grid.blocked, grid.resolution_mm, grid.origin_mm, 800.0, 60.0)
    assert rc.plan_collisions(result.plan.waypoints) == []
    # no step asks more than the maps give at its own gait and parameter
    assert steps_beyond_maps(result.plan.waypoints, maps) == []
    last = result.plan.waypoints[-1]
    assert math.hypot(last.x_mm - goal[0], last.y_mm - goal[1]) <= 100.0
    # every crawl goes the way the body faces (the chord of an arc bisects its headings)
    wps = result.plan.waypoints
    for a, b in pairwise(wps):
        if b.gait == "rectilinear" and math.hypot(b.x_mm - a.x_mm, b.y_mm - a.y_mm) > 1.0:
            chord = math.degrees(math.atan2(b.y_mm - a.y_mm, b.x_mm - a.x_mm))
            mean = 0.5 * (a.theta_deg + b.theta_deg)
            assert abs((chord - mean + 180) % 360 - 180) <= 5.0
    # the plan survives its own codec
    assert decode_plan(encode_plan(result.plan)) == result.plan


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_plans_are_collision_free_and_reach_the_goal(planned, maps, name):
    sc, grid, result = planned[name]
    assert_sound(grid, result, sc.goal, maps)
    p = result.plan
    assert p.waypoints[0].x_mm == sc.start[0] and p.waypoints[0].theta_deg == sc.start[2]
    assert {w.gait for w in p.waypoints[1:]} <= set(MAPPED_GAITS)
    assert p.robot == "snake1" and p.map == name


@pytest.mark.parametrize("name", SCENARIOS)
def test_scenario_plans_on_maps_whose_turn_levels_off(robot, name):
    """The maps of the varied world with its servos tuned (``maps/mujoco_varied-tuned.json``):
    Turn-in-Place's ω levels off past 80 mm while its drift grows as Ā², so a turn at its
    fastest drifts 3 mm a degree against 1.1 at its least. Each scenario plans there, sound
    (rooms' start turn at the fastest rate drifts its body into the furniture: the planner
    turns at the rate of least drift with half its tracking margin)."""
    maps = load_gait_maps(PAPER_MAPS.parent / "mujoco_varied-tuned.json")
    sc, grid = load_scenario(name)
    result = plan_route(grid, robot, maps, sc.start, sc.goal, CREATED)
    assert_sound(grid, result, sc.goal, maps)
    if name == "rooms":
        assert result.tracking_margin_mm == pytest.approx(30.0)
        least = least_drift_rate(maps.tip)
        turns = [w for w in result.plan.waypoints if w.gait == "tip"]
        assert turns and all(abs(maps.tip.omega(w.param)) <= least + 1e-6 for w in turns[:6])


def _random_map(seed: int) -> tuple[OccupancyGrid, tuple, tuple]:
    rng = np.random.default_rng(seed)
    res = 25.0
    h, w = 240, 360  # 6 m × 9 m
    blocked = np.zeros((h, w), bool)
    blocked[:4], blocked[-4:], blocked[:, :4], blocked[:, -4:] = True, True, True, True
    for _ in range(rng.integers(4, 9)):
        cx, cy = rng.uniform(2000, 7000), rng.uniform(800, 5200)
        bw, bh = rng.uniform(300, 1200), rng.uniform(300, 1200)
        blocked[int((cy - bh / 2) / res):int((cy + bh / 2) / res),
                int((cx - bw / 2) / res):int((cx + bw / 2) / res)] = True
    return OccupancyGrid(blocked, res, (0.0, 0.0), f"random{seed}"), (700.0, 700.0, 0.0), \
        (8300.0, 5300.0)


@pytest.mark.parametrize("seed", [1, 2, 3, 4])
def test_random_maps(robot, maps, seed):
    grid, start, goal = _random_map(seed)
    try:
        result = plan_route(grid, robot, maps, start, goal, CREATED)
    except (GoalUnreachable, GoalInCollision):
        # a random map may wall the goal in; the lattice says so, and that is an answer
        pytest.skip("goal walled in on this random map")
    assert_sound(grid, result, goal, maps)


def run_closed_loop(plan, maps, start, rc, rng, dt=0.5, bias=(0.92, 0.5, 0.15),
                    noise=(2.0, 1.0, 0.3)):
    """Unicycle moved by the maps, with a speed scale, lateral and turn-rate bias, and noise."""
    pose, idx, t, hits = start, 1, 0.0, 0
    cmd = None
    while t < 2 * plan.duration_s + 100:
        cmd = track(plan, idx, pose, t, maps)
        idx = cmd.index
        if cmd.done:
            break
        vx, vy, w = body_velocity(maps, cmd.gait, cmd.param)
        xi = (vx * bias[0] + rng.normal(0, noise[0]), vy + bias[1] + rng.normal(0, noise[1]),
              w + bias[2] + rng.normal(0, noise[2]))
        pose = step_pose(pose, xi, dt)
        t += dt
        hits += rc.collides(*pose)
    return pose, t, hits, cmd


@pytest.mark.parametrize("name", SCENARIOS)
def test_closed_loop_tracking_reaches_goal(planned, maps, name):
    sc, grid, result = planned[name]
    rc = RectangleChecker(grid.blocked, grid.resolution_mm, grid.origin_mm)
    for seed in (1, 2):
        pose, t, hits, cmd = run_closed_loop(result.plan, maps, sc.start, rc,
                                             np.random.default_rng(seed))
        assert cmd.done
        assert math.hypot(pose[0] - sc.goal[0], pose[1] - sc.goal[1]) <= 100.0
        assert hits == 0
        assert t < 1.2 * result.plan.duration_s + 30


def _box_world():
    blocked = np.zeros((160, 240), bool)  # 4 m × 6 m at 25 mm
    blocked[:4], blocked[-4:], blocked[:, :4], blocked[:, -4:] = True, True, True, True
    blocked[:, 120:124] = True            # a wall across the middle: right half unreachable
    blocked[60:100, 40:80] = True          # a box on the left
    return OccupancyGrid(blocked, 25.0, (0.0, 0.0), "box")


def test_unreachable_goal(robot, maps):
    with pytest.raises(GoalUnreachable, match="cannot be reached"):
        plan_route(_box_world(), robot, maps, (1500, 600, 0), (4500, 2000), CREATED)


def test_goal_inside_obstacle(robot, maps):
    with pytest.raises(GoalInCollision, match="inside an obstacle") as info:
        plan_route(_box_world(), robot, maps, (1500, 600, 0), (1500, 2000), CREATED)
    assert "1500" in str(info.value) and isinstance(info.value, SnakectlError)
    with pytest.raises(GoalInCollision, match="fits there at no heading"):
        plan_route(_box_world(), robot, maps, (1500, 600, 0), (2010, 2000), CREATED)


def test_start_in_collision(robot, maps):
    with pytest.raises(StartInCollision, match="overlaps an obstacle") as info:
        plan_route(_box_world(), robot, maps, (1500, 2000, 90), (600, 3400), CREATED)
    assert "1500 mm, 2000 mm, 90 deg" in str(info.value)


def test_footprint_comes_from_the_robot_description(maps):
    """A wider body (robot.body_width_mm = 200 mm) is planned and checked as wider."""
    import tomllib

    from gaits.robot import robot_from_mapping
    from snakectl.config import DEFAULT_ROBOT_FILE

    raw = tomllib.loads(DEFAULT_ROBOT_FILE.read_text())
    raw["body_width_mm"] = 200.0
    wide = robot_from_mapping(raw)
    sc, grid = load_scenario("clutter")
    result = plan_route(grid, wide, maps, sc.start, sc.goal, CREATED)
    rc = RectangleChecker(grid.blocked, grid.resolution_mm, grid.origin_mm, 800.0, 200.0)
    assert rc.plan_collisions(result.plan.waypoints) == []


def test_goal_at_the_start_is_a_one_waypoint_plan(robot, maps):
    sc, grid = load_scenario("clutter")
    r = plan_route(grid, robot, maps, sc.start, (sc.start[0] + 20, sc.start[1] + 10), CREATED)
    assert r.method == "at goal" and len(r.plan.waypoints) == 1
    assert decode_plan(encode_plan(r.plan)) == r.plan
    assert track(r.plan, 1, sc.start, 0.0, maps).done
