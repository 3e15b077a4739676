"""The robot's set of gaits in the planner: the set from configuration is honoured (a plan
names only its gaits), the default is the paper's pair and plans as before, and where a
turn must fit a space the turning gait whose swept circle fits is chosen (known answers
from the geometry of a square room)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gaits.names import Gait
from gaits.robot import DEFAULT_GAITS, robot_from_toml
from planner.errors import PlanningError
from planner.footprint import BodyChecker, Footprint
from planner.pipeline import PlannerConfig, plan_route
from planner.plan import encode_plan
from planner.refine import SWEPT_RADIUS_MM, TurnChoice, turn_rate_max
from planner.world import OccupancyGrid
from snakectl.config import REPO_ROOT
from snakectl.mapfiles import load_gait_maps, load_scenario

CREATED = "2026-01-01T00:00:00+00:00"
RES = 25.0


@pytest.fixture(scope="module")
def world_maps():
    """The MuJoCo world's set: Turn-in-Place, Rectilinear and the four other turning gaits."""
    return load_gait_maps(REPO_ROOT / "maps" / "mujoco.json")


def square_room(inner_mm: float, size_mm: float = 3000.0) -> OccupancyGrid:
    """Blocked everywhere but a square of side ``inner_mm`` centred on (size/2, size/2)."""
    n = round(size_mm / RES)
    blocked = np.ones((n, n), dtype=bool)
    lo, hi = round((size_mm - inner_mm) / 2 / RES), round((size_mm + inner_mm) / 2 / RES)
    blocked[lo:hi, lo:hi] = False
    return OccupancyGrid(blocked, RES, (0.0, 0.0), "room")


def test_free_circle_of_a_square_room_is_its_half_width_less_a_cell_diagonal():
    # the centre of a 1000 mm room is 500 mm from every wall; the test is conservative by
    # at most one cell's diagonal (25·√2 mm) and never optimistic
    checker = BodyChecker(square_room(1000.0), Footprint())
    free = checker.clearance_mm(1500.0, 1500.0)
    assert 500.0 - RES * math.sqrt(2) - 1e-9 <= free <= 500.0
    assert checker.clearance_mm(1500.0 + 300.0, 1500.0) <= 200.0
    assert checker.clearance_mm(-10.0, 1500.0) == 0.0  # off the map


def test_swept_circle_preference_picks_the_gait_that_fits(world_maps):
    checker = BodyChecker(square_room(1000.0), Footprint())
    centre = (1500.0, 1500.0)
    # frequency turning is the faster of the two by their maps, Turn-in-Place the tighter
    assert turn_rate_max(world_maps, Gait.FREQUENCY_TURNING) > turn_rate_max(world_maps, Gait.TIP)
    assert SWEPT_RADIUS_MM[Gait.TIP] < 465.0 < SWEPT_RADIUS_MM[Gait.FREQUENCY_TURNING]
    both = TurnChoice((Gait.TIP, Gait.FREQUENCY_TURNING), clearance=checker.clearance_mm)
    assert both.choose(*centre, world_maps) is Gait.TIP  # 491 mm does not fit in ≥ 465 mm
    open_room = BodyChecker(square_room(2000.0), Footprint())
    roomy = TurnChoice((Gait.TIP, Gait.FREQUENCY_TURNING), clearance=open_room.clearance_mm)
    assert roomy.choose(*centre, world_maps) is Gait.FREQUENCY_TURNING  # 1000 mm: both fit
    # nothing fits (conical sidewinding 858 mm, frequency turning 491 mm): the fastest
    wide = TurnChoice((Gait.CONICAL_SIDEWINDING, Gait.FREQUENCY_TURNING),
                      clearance=checker.clearance_mm)
    fastest = max(wide.gaits, key=lambda g: turn_rate_max(world_maps, g))
    assert wide.choose(*centre, world_maps) is fastest
    # a swept circle given by configuration replaces the measured one
    told = TurnChoice((Gait.TIP, Gait.FREQUENCY_TURNING), (407.0, 450.0), checker.clearance_mm)
    assert told.choose(*centre, world_maps) is Gait.FREQUENCY_TURNING
    cfg = PlannerConfig(gaits=(Gait.RECTILINEAR, Gait.TIP, Gait.FREQUENCY_TURNING),
                        swept_radius_mm=((Gait.FREQUENCY_TURNING, 450.0),))
    assert cfg.turn_choice(world_maps, None).swept_radius_mm == (407.0, 450.0)


@pytest.mark.parametrize("turning", [Gait.OMEGA, Gait.CMU_TURN, Gait.CONICAL_SIDEWINDING,
                                     Gait.FREQUENCY_TURNING])
def test_a_plan_names_only_the_gaits_of_the_set(robot, world_maps, turning):
    """In an open 8 m room with the goal to the left, the plan turns there with the one
    turning gait it has (the Omega Turn crawls 28 mm/s forward as it turns at 1–2 °/s, and
    finds no plan in the scenarios' rooms: it needs the space)."""
    grid = square_room(8000.0, 8400.0)
    start, goal = (2000.0, 2000.0, 0.0), (2000.0, 6500.0)  # a quarter turn left
    cfg = PlannerConfig(gaits=(Gait.RECTILINEAR, turning))
    plan = plan_route(grid, robot, world_maps, start, goal, CREATED, cfg).plan
    assert {w.gait for w in plan.waypoints[1:]} == {Gait.RECTILINEAR, turning}
    end = plan.waypoints[-1]
    assert math.hypot(end.x_mm - goal[0], end.y_mm - goal[1]) <= 100.0


def test_cmu_turn_alone_plans_the_rooms_scenario_without_turn_in_place(robot, world_maps):
    sc, grid = load_scenario("rooms")
    cfg = PlannerConfig(gaits=(Gait.RECTILINEAR, Gait.CMU_TURN))
    plan = plan_route(grid, robot, world_maps, sc.start, sc.goal, CREATED, cfg).plan
    assert {w.gait for w in plan.waypoints[1:]} == {Gait.RECTILINEAR, Gait.CMU_TURN}


def test_default_set_is_the_papers_pair_and_plans_as_without_the_other_maps(robot,
                                                                             world_maps):
    """The default gaits plan with Turn-in-Place and Rectilinear only, whatever other maps
    the set holds: the same bytes as with the pair alone given, and as with maps holding
    only the pair."""
    assert PlannerConfig().gaits == DEFAULT_GAITS == (Gait.TIP, Gait.RECTILINEAR)
    assert robot.gaits == DEFAULT_GAITS  # config/robot.toml says so
    pair_only = type(world_maps).of(world_maps.tip, world_maps.rectilinear)
    for name in ("rooms",):
        sc, grid = load_scenario(name)
        texts = {encode_plan(plan_route(grid, robot, m, sc.start, sc.goal, CREATED, c).plan)
                 for m, c in ((world_maps, PlannerConfig()), (pair_only, PlannerConfig()),
                              (world_maps, PlannerConfig(gaits=DEFAULT_GAITS[::-1])))}
        assert len(texts) == 1
        assert '"tip"' in next(iter(texts))


def test_a_set_the_planner_cannot_use_is_refused_by_name(robot, world_maps):
    sc, grid = load_scenario("rooms")
    for gaits, words in (((Gait.RECTILINEAR,), "at least one turning gait"),
                         ((Gait.TIP,), "needs rectilinear"),
                         ((Gait.RECTILINEAR, Gait.OMEGA), "omega: no control-to-action map")):
        maps = world_maps if gaits != (Gait.RECTILINEAR, Gait.OMEGA) else \
            type(world_maps).of(world_maps.tip, world_maps.rectilinear)
        with pytest.raises(PlanningError, match=words):
            plan_route(grid, robot, maps, sc.start, sc.goal, CREATED,
                       PlannerConfig(gaits=gaits))


def test_robot_description_names_its_gaits():
    text = (REPO_ROOT / "config" / "robot.toml").read_text(encoding="utf-8")
    robot = robot_from_toml(text.replace('gaits = ["tip", "rectilinear"]',
                                         'gaits = ["rectilinear", "cmu-turn"]'))
    assert robot.gaits == (Gait.RECTILINEAR, Gait.CMU_TURN)
    for bad, key in (('gaits = ["rectilinear", "walk"]', "gaits[1]"),
                     ('gaits = ["tip", "tip"]', "gaits[1]"), ("gaits = []", "gaits")):
        with pytest.raises(Exception, match=key.replace("[", r"\[")):
            robot_from_toml(text.replace('gaits = ["tip", "rectilinear"]', bad))
