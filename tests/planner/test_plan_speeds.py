"""A plan asks at most what the maps give: every step of the three scenarios' plans, with the
maps ``snakectl plan`` uses by default (the robot's own, of the world it runs in), within the
maps' speed and turn rate at the step's own gait and parameter; the rules that make it so on
known answers (a crawl of a fraction of a cycle, a bend on a map that slows on bends); and
the daemon's check that refuses a step beyond its own gait's limits."""

from __future__ import annotations

import numpy as np
import pytest

from gaits.maps import ControlToActionMap, GaitMaps, linear_maps
from gaits.names import Gait
from planner.errors import PlanValidationError
from planner.pipeline import plan_route
from planner.plan import Plan, PlanLimits, Waypoint, decode_plan, encode_plan
from planner.refine import RefineConfig, rl_line, rl_step
from snakectl.mapfiles import DEFAULT_MAPS, load_gait_maps, load_scenario
from tests.support.plan_checks import steps_beyond_maps

CREATED = "2026-01-01T00:00:00+00:00"
pytestmark = pytest.mark.xdist_group("plan_scenarios")


@pytest.fixture(scope="module")
def world_maps() -> GaitMaps:
    return load_gait_maps(DEFAULT_MAPS)  # what `snakectl plan` plans with by default


@pytest.mark.parametrize("name", ["corridor", "clutter", "rooms"])
def test_no_step_of_a_scenario_plan_asks_more_than_the_maps(robot, world_maps, name):
    sc, grid = load_scenario(name)
    plan = plan_route(grid, robot, world_maps, sc.start, sc.goal, CREATED).plan
    assert steps_beyond_maps(plan.waypoints, world_maps) == []
    # and the daemon's check, built from the same maps, takes it
    assert decode_plan(encode_plan(plan), limits=PlanLimits.from_maps(world_maps)) == plan


def test_a_line_of_a_fraction_of_a_cycle_gets_the_next_whole_cycle():
    maps = linear_maps()  # Φ^RL_x = 36 mm/s at every κ
    cfg = RefineConfig(rl_frequency_hz=-0.4)  # T^RL = 2.5 s: 90 mm a cycle
    line = rl_line(0.0, 0.0, 1.49 * 90.0, 0.0, 0.0, 0.0, maps, cfg)
    assert len(line) == 2 and line[-1].t_s == pytest.approx(5.0)  # 26.8 mm/s, not 53.6
    exact = rl_line(0.0, 0.0, 3 * 90.0, 0.0, 0.0, 0.0, maps, cfg)
    assert len(exact) == 3  # a whole number of cycles gets exactly that many


def _slowing_map() -> ControlToActionMap:
    """Rectilinear: v(κ) = 36·(1 − (κ/0.003)²) mm/s, ω(κ) = −1696.7·κ deg/s on |κ| ≤ 0.0015."""
    k = np.linspace(-1.5e-3, 1.5e-3, 7)
    xi = np.stack([36.0 * (1 - (k / 3e-3) ** 2), 0 * k, -1696.7 * k], 1)
    return ControlToActionMap.from_points(Gait.RECTILINEAR, k, xi, "test: slows on bends",
                                          degrees={"x": 2})


def test_a_bend_is_timed_at_the_speed_the_map_gives_on_it():
    rl = _slowing_map()
    length, turn = 180.0, 6.0  # mm, deg: 1/30 deg per mm
    kappa, dt = rl_step(length, turn, rl)
    x, _, w = rl.evaluate(kappa)
    assert w / x == pytest.approx(turn / length, rel=1e-9)  # the map turns as the arc does
    assert dt == pytest.approx(length / x, rel=1e-9)        # at the map's speed there
    assert float(x) < 36.0 and dt > length / 36.0           # slower than at κ = 0
    # beyond the map's fastest turn: κ saturates and the step takes as long as the turn
    kappa, dt = rl_step(10.0, 20.0, rl)
    assert kappa == pytest.approx(-1.5e-3)
    assert dt == pytest.approx(20.0 / abs(rl.omega(kappa)))


def _plan(*wps: Waypoint) -> str:
    return encode_plan(Plan("snake1", CREATED, "m", wps))


def test_the_daemon_holds_a_step_to_its_own_gaits_limits(world_maps):
    limits = PlanLimits.from_maps(world_maps)
    v_rl = float(world_maps.rectilinear.evaluate(0.0)[0])
    tip = world_maps.tip
    x, y, _ = tip.evaluate(np.linspace(tip.param_min, tip.param_max, 241))
    v_tip = float(np.max(np.hypot(x, y)))
    start = Waypoint(0.0, 0.0, 0.0, 0.0, Gait.RECTILINEAR, 0.0)
    # a Turn-in-Place step that crawls at 0.9 × the Rectilinear gait's speed for 100 s
    fast_tip = Waypoint(100.0, 0.9 * v_rl * 100.0, 0.0, 0.0, Gait.TIP, 0.0)
    assert 0.9 * v_rl > 1.25 * v_tip
    with pytest.raises(PlanValidationError) as info:
        decode_plan(_plan(start, fast_tip), limits=limits)
    assert "the maps give tip at most" in str(info.value)
    # a crawl at 1.3 × the maps for 50 s: inside the old ×1.5, beyond the ×1.25 now
    over = Waypoint(50.0, 1.3 * v_rl * 50.0, 0.0, 0.0, Gait.RECTILINEAR, 0.0)
    with pytest.raises(PlanValidationError, match="the maps give rectilinear at most"):
        decode_plan(_plan(start, over), limits=limits)
    ok = Waypoint(50.0, v_rl * 50.0, 0.0, 0.0, Gait.RECTILINEAR, 0.0)
    assert decode_plan(_plan(start, ok), limits=limits).waypoints[-1] == ok
