"""What the planning service's workers run, in this process: a plan to a goal with a
heading ends at that heading, checked; a turn that cannot be made is refused naming the
heading; the daemon's intake checks are applied as the daemon applies them."""

from __future__ import annotations

import json

import numpy as np

from gaits.robot import robot_to_mapping
from planner.plan import decode_plan
from planner.world import OccupancyGrid
from snakectl.planner_jobs import HEADING_TOLERANCE_DEG, PlanJob, check_job, plan_job
from tests.snakectl.test_planner_service import box_grid


def job(robot, maps, **kw) -> PlanJob:
    base = dict(request_id="j", robot=robot_to_mapping(robot), maps=maps.to_mapping(),
                grid=box_grid(), start=(0.0, 0.0, 0.0), goal=(1200.0, 0.0), heading_deg=None,
                created="2026-12-22T00:00:00+00:00")
    return PlanJob(**(base | kw))


def test_a_goal_heading_ends_the_plan_turned_to_it(robot, maps):
    plain = plan_job(job(robot, maps))
    turned = plan_job(job(robot, maps, heading_deg=90.0))
    assert plain.plan is not None and turned.plan is not None, turned.problems
    end = decode_plan(turned.plan).waypoints[-1]
    err = (end.theta_deg - 90.0 + 180.0) % 360.0 - 180.0
    assert abs(err) <= HEADING_TOLERANCE_DEG + 1.0
    assert end.gait == "tip"
    assert turned.duration_s > plain.duration_s  # the turn takes time
    assert check_job(turned.plan, robot.name, maps.to_mapping(), 2_000_000, 20_000) == []


def test_a_turn_the_walls_do_not_allow_is_refused_naming_the_heading(robot, maps):
    # a corridor just wider than the body: it can crawl along it, not turn across it
    blocked = np.zeros((9, 80), dtype=bool)
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    narrow = OccupancyGrid(blocked, 50.0, (-1500.0, -225.0), "narrow")
    out = plan_job(job(robot, maps, grid=narrow, heading_deg=90.0))
    assert out.plan is None
    assert [(p.field, p.value) for p in out.problems] == [("goal.theta_deg", 90.0)]


def test_the_intake_checks_name_what_the_daemon_would_refuse(robot, maps):
    made = plan_job(job(robot, maps))
    assert made.plan is not None
    other = json.loads(made.plan) | {"robot": "someone-else"}
    problems = check_job(json.dumps(other).encode(), robot.name, maps.to_mapping(),
                         2_000_000, 20_000)
    assert [p.field for p in problems] == ["robot"]
    few = check_job(made.plan, robot.name, maps.to_mapping(), 2_000_000, 3)
    assert [p.field for p in few] == ["waypoints"]
