"""The fleet's schedule on known answers, checked with none of its own code.

Crossing, head-on and following routes on straight crawls (35 mm/s, the robot's crawl);
every issued pair is checked from the plans' waypoints alone: the poses interpolated every
0.05 s (idle before a plan starts and after it ends), each body as its twelve link
rectangles (shapely polygons), and the distance between two robots' links kept at least
the margin plus both tracking errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gaits.errors import ConfigError
from gaits.names import Gait
from planner.plan import Plan, PlanLimits, Waypoint, check_feasible, decode_plan, encode_plan
from planner.schedule import FleetSchedule, ScheduleConflict, ScheduleSettings, with_wait
from snakectl.config import FLEET_FILE, load_fleet_settings
from tests.support.plan_checks import closest_mm, poses_at

V = 35.0  # mm/s
TRACKING = 122.5
MARGIN = 100.0


def crawl(name: str, start: tuple[float, float], heading_deg: float, length_mm: float,
          dt: float = 2.0) -> Plan:
    c, s = math.cos(math.radians(heading_deg)), math.sin(math.radians(heading_deg))
    n = round(length_mm / (V * dt))
    wps = tuple(Waypoint(i * dt, start[0] + c * V * dt * i, start[1] + s * V * dt * i,
                         heading_deg, Gait.RECTILINEAR, 0.0) for i in range(n + 1))
    return Plan(name, "2026-01-01T00:00:00+00:00", "m", wps)


@pytest.fixture
def schedule(robot):
    return FleetSchedule(robot, ScheduleSettings(tracking_error_mm=TRACKING,
                                                 margin_mm=MARGIN))


def test_the_settings_come_from_the_fleet_file(tmp_path):
    s = load_fleet_settings()
    text = FLEET_FILE.read_text()
    assert f"tracking_error_p99_mm = {s.tracking_error_mm}" in text
    bad = tmp_path / "fleet.toml"
    bad.write_text("tracking_error_p99_mm = 120.0\nmargn_mm = 5\n")
    with pytest.raises(ConfigError, match="margn_mm"):
        load_fleet_settings(bad)
    bad.write_text("margin_mm = 50.0\n")
    with pytest.raises(ConfigError, match="tracking_error_p99_mm"):
        load_fleet_settings(bad)
    bad.write_text("tracking_error_p99_mm = -1\n")
    with pytest.raises(ConfigError, match="tracking_error_mm"):
        load_fleet_settings(bad)


def test_two_crossing_plans_the_second_waits_and_they_never_meet(schedule, robot):
    a = crawl("alpha", (-3000.0, 0.0), 0.0, 6000.0)
    b = crawl("beta", (0.0, -3000.0), 90.0, 6000.0)
    # unscheduled, the two meet at the crossing (both get there at 86 s)
    assert closest_mm(robot, (a, 0.0), (b, 0.0)) == 0.0
    assert schedule.issue("alpha", a, 0.0) == a  # first come: as planned
    issued = schedule.issue("beta", b, 0.0)
    w = issued.waypoints
    assert w[1].gait == Gait.HOLD and (w[1].x_mm, w[1].y_mm) == (w[0].x_mm, w[0].y_mm)
    wait = w[1].t_s - w[0].t_s
    assert wait > 0 and issued.duration_s == pytest.approx(b.duration_s + wait)
    need = MARGIN + 2 * TRACKING
    assert closest_mm(robot, (a, 0.0), (issued, 0.0)) >= need
    # not much longer than it must be: 5 s less (175 mm of crawl) and the links come
    # within the margin (the schedule's own conservatism: round ends, the sampling bound)
    shorter = with_wait(b, wait - 5.0)
    assert closest_mm(robot, (a, 0.0), (shorter, 0.0)) < need
    # the plan as issued is still a plan the daemon takes (the hold asks no speed)
    assert not check_feasible(issued, PlanLimits(36.0, 10.0))
    assert decode_plan(encode_plan(issued)) == issued


def test_a_plan_clear_of_the_others_is_issued_unchanged(schedule, robot):
    a = crawl("alpha", (-3000.0, 0.0), 0.0, 6000.0)
    b = crawl("beta", (-3000.0, 1000.0), 0.0, 6000.0)  # alongside, 1 m away
    schedule.issue("alpha", a, 0.0)
    assert schedule.issue("beta", b, 0.0) == b
    assert closest_mm(robot, (a, 0.0), (b, 0.0)) >= MARGIN + 2 * TRACKING


def test_head_on_in_a_corridor_is_refused_naming_the_other(schedule):
    # both in one corridor, facing each other: beta sits where alpha's plan goes
    a = crawl("alpha", (-3000.0, 0.0), 0.0, 6000.0)
    b = crawl("beta", (3000.0, 0.0), 180.0, 6000.0)
    schedule.place("beta", (3000.0, 0.0, 180.0))
    with pytest.raises(ScheduleConflict) as err:
        schedule.issue("alpha", a, 0.0)
    assert err.value.other == "beta" and err.value.parked
    assert "beta" in str(err.value) and "route round" in str(err.value)
    assert schedule.plan_of("alpha") is None  # nothing changed
    # and the other way round: beta's plan meets alpha waiting at its start
    schedule.place("alpha", (-3000.0, 0.0, 0.0))
    with pytest.raises(ScheduleConflict, match="alpha"):
        schedule.issue("beta", b, 0.0)


def test_a_goal_on_anothers_route_waits_until_it_has_passed(schedule, robot):
    # alpha crawls 6 m east; beta's goal is on alpha's route: it must not park there
    # before alpha has gone by
    a = crawl("alpha", (-3000.0, 0.0), 0.0, 6000.0)
    b = crawl("beta", (0.0, -1500.0), 90.0, 1500.0)
    schedule.issue("alpha", a, 0.0)
    issued = schedule.issue("beta", b, 0.0)
    assert issued.waypoints[1].gait == Gait.HOLD
    assert closest_mm(robot, (a, 0.0), (issued, 0.0)) >= MARGIN + 2 * TRACKING


def test_a_wait_past_the_bound_is_refused(robot):
    sched = FleetSchedule(robot, ScheduleSettings(tracking_error_mm=TRACKING,
                                                  margin_mm=MARGIN, max_delay_s=10.0))
    sched.issue("alpha", crawl("alpha", (-3000.0, 0.0), 0.0, 6000.0), 0.0)
    with pytest.raises(ScheduleConflict, match="no wait of at most 10 s") as err:
        sched.issue("beta", crawl("beta", (0.0, -3000.0), 90.0, 6000.0), 0.0)
    assert err.value.other == "alpha" and not err.value.parked


def test_robots_already_close_may_move_apart(schedule):
    # two robots parked 300 mm apart (within the clearance): the one leaving is not refused
    schedule.place("beta", (0.0, 300.0, 0.0))
    away = crawl("alpha", (0.0, 0.0), -90.0, 2000.0)
    assert schedule.issue("alpha", away, 0.0) == away


def test_the_last_footprint_stays_until_replaced(schedule):
    a = crawl("alpha", (0.0, 0.0), 0.0, 700.0)
    schedule.issue("alpha", a, 10.0)
    end = a.waypoints[-1]
    for t in (0.0, 10.0 + a.duration_s, 1e5):
        f = schedule.footprints(t)["alpha"]
        want = (0.0, 0.0) if t < 10.0 else (end.x_mm, end.y_mm)
        assert (f.x_mm, f.y_mm) == pytest.approx(want)
        assert f.radius_mm >= robot_half_width(schedule) + TRACKING


def robot_half_width(schedule) -> float:
    return schedule.robot.body_width_mm / 2


def test_a_robot_behind_its_plan_is_reported_with_its_lag(schedule):
    a = crawl("alpha", (0.0, 0.0), 0.0, 3500.0)
    schedule.issue("alpha", a, 0.0)
    assert schedule.behind("alpha", 50.0, schedule.expected_pose("alpha", 50.0)) is None
    # still 100 mm short of where it should be: within the allowance
    x = schedule.expected_pose("alpha", 50.0)[0]
    assert schedule.behind("alpha", 50.0, (x - 100.0, 0.0, 0.0)) is None
    # where the plan had it 20 s ago: 700 mm behind, 20 s late
    late = schedule.behind("alpha", 50.0, (x - 20 * V, 0.0, 0.0))
    assert late is not None
    assert late.distance_mm == pytest.approx(20 * V)
    assert late.lag_s == pytest.approx(20.0, abs=schedule.settings.step_s)
    assert schedule.behind("nobody", 50.0, (0.0, 0.0, 0.0)) is None


def test_a_plan_moving_too_far_between_samples_is_refused(robot):
    sched = FleetSchedule(robot, ScheduleSettings(tracking_error_mm=TRACKING, step_s=5.0))
    with pytest.raises(Exception, match="lower step_s"):
        sched.issue("alpha", crawl("alpha", (0.0, 0.0), 0.0, 3000.0), 0.0)


def test_a_hold_is_read_written_and_held_to_its_pose(robot):
    from drivers import messages as m
    from gaits.registry import UnknownGaitError, get_gait
    from gaits.robot import robot_from_mapping, robot_to_mapping
    from planner.errors import PlanValidationError

    issued = with_wait(crawl("alpha", (0.0, 0.0), 0.0, 700.0), 12.0)
    text = encode_plan(issued)
    assert '"gait": "hold"' in text and decode_plan(text) == issued
    limits = PlanLimits(36.0, 10.0)
    data = issued.to_mapping()
    data["waypoints"][1]["x_mm"] = 200.0  # a hold that moves 200 mm
    with pytest.raises(PlanValidationError, match=r"waypoints\[1\].*a hold stays"):
        decode_plan(data, limits=limits)
    data = issued.to_mapping()
    data["waypoints"][1]["param"] = 1.0
    with pytest.raises(PlanValidationError, match=r"waypoints\[1\]\.param"):
        decode_plan(data)
    # not a gait anywhere else: a direct command, a robot's gaits, the registry
    with pytest.raises(m.MessageError, match="wait, not a gait"):
        m.decode(b'{"cmd": "gait", "gait": "hold", "param": 0.0}', m.Command)
    desc = robot_to_mapping(robot)
    desc["gaits"] = ["tip", "rectilinear", "hold"]
    with pytest.raises(ConfigError, match="gaits"):
        robot_from_mapping(desc)
    with pytest.raises(UnknownGaitError, match="wait"):
        get_gait("hold")


def test_a_late_robot_holds_the_plans_behind_it(schedule, robot):
    a = crawl("alpha", (-3000.0, 0.0), 0.0, 6000.0)
    b = crawl("beta", (0.0, -3000.0), 90.0, 6000.0)
    schedule.issue("alpha", a, 0.0)
    b_issued = schedule.issue("beta", b, 0.0)
    # alpha is 30 s late at t = 60 s: where its plan had it at 30 s
    late = schedule.behind("alpha", 60.0, tuple(poses_at(a, 0.0, np.array([30.0]))[0]))
    assert late is not None and late.lag_s == pytest.approx(30.0, abs=0.25)
    held = schedule.hold_behind("alpha", 60.0, late.lag_s)
    assert [h.robot for h in held] == ["beta"] and held[0].plan is not None
    h = held[0]
    assert h.plan.waypoints[1].gait == Gait.HOLD and h.wait_s > 0
    # beta: its issued plan until the hold takes over, then the new one
    t0 = h.start_time_s
    before = [w for w in b_issued.waypoints if w.t_s < t0]
    after = [Waypoint(w.t_s + t0, w.x_mm, w.y_mm, w.theta_deg, w.gait, w.param)
             for w in h.plan.waypoints]
    beta = Plan("beta", b.created, b.map, (*before, *after))
    alpha_late = with_wait(a, late.lag_s)  # the same body, 30 s later
    assert closest_mm(robot, (alpha_late, 0.0), (beta, 0.0)) >= MARGIN + 2 * TRACKING
    # without the hold, beta would have met alpha
    assert closest_mm(robot, (alpha_late, 0.0), (b_issued, 0.0)) < MARGIN + 2 * TRACKING
    assert schedule.plan_of("beta") == (h.plan, t0)
