"""What the planning service's worker processes run: plan one request, check one plan.

Pure functions over picklable values (a :class:`PlanJob` in, a :class:`JobResult` or a
list of problems out), importing only the planner and the daemon's plan check — not the
bus — so a spawned worker starts light. :func:`plan_job` plans as ``snakectl plan`` does
(:func:`planner.pipeline.plan_route` with the robot's description and maps, as its daemon
gave them) and, for a goal with a heading, ends the plan with a turn in place to it, checked
like the rest of the plan; :func:`check_job` applies the checks the daemon's intake applies
(:func:`firmware_host.plan_intake.check_plan`: the robot's name, the caps, the speeds its
maps give). Neither raises for what a request can cause: every problem is returned.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Any

from gaits.errors import Problem
from gaits.maps import GaitMaps
from gaits.robot import robot_from_mapping
from planner.errors import GoalInCollision, GoalUnreachable, PlanningError, StartInCollision
from planner.footprint import BodyChecker, Footprint
from planner.pipeline import PlannerConfig, collisions, plan_route
from planner.plan import Plan, PlanLimits, encode_plan
from planner.refine import tip_block
from planner.world import OccupancyGrid

#: a heading error below this is not worth a turn in place
HEADING_TOLERANCE_DEG = 2.0


@dataclass(frozen=True)
class PlanJob:
    """One request as the worker gets it: the robot (its description's mapping and its maps'
    mapping, as the daemon published them), the occupancy grid, the start pose (mm, mm,
    deg) and the goal (mm, mm, and a heading in deg or None), the planner settings the
    request overrides (None: the planner's defaults), and the plan's creation stamp."""

    request_id: str
    robot: dict[str, Any]
    maps: dict[str, Any]
    grid: OccupancyGrid
    start: tuple[float, float, float]
    goal: tuple[float, float]
    heading_deg: float | None
    created: str
    tracking_margin_mm: float | None = None
    goal_tolerance_mm: float | None = None


@dataclass(frozen=True)
class JobResult:
    """The plan's JSON bytes (``snakectl.plan/1``), its duration and waypoint count, and the
    worker's wall time; or, with ``plan`` None, the problems that stopped it."""

    plan: bytes | None
    duration_s: float = 0.0
    waypoints: int = 0
    planning_s: float = 0.0
    method: str = ""
    problems: tuple[Problem, ...] = ()


def planner_config(job: PlanJob) -> PlannerConfig:
    cfg = PlannerConfig()
    if job.tracking_margin_mm is not None:
        cfg = replace(cfg, tracking_margin_mm=job.tracking_margin_mm)
    if job.goal_tolerance_mm is not None:
        cfg = replace(cfg, goal_tolerance_mm=job.goal_tolerance_mm)
    return cfg


def plan_job(job: PlanJob) -> JobResult:
    """Plan ``job`` (module doc). Never raises for a start, goal or map the planner refuses:
    the result names the field (``pose``, ``goal``, ``plan``) with the planner's words."""
    t0 = time.perf_counter()
    try:
        robot = robot_from_mapping(job.robot, source="the robot's description")
        maps = GaitMaps.from_mapping(job.maps, source="the robot's maps")
        cfg = planner_config(job)
        result = plan_route(job.grid, robot, maps, job.start, job.goal, job.created, cfg)
        plan = result.plan
        if job.heading_deg is not None:
            plan = _turn_to(plan, job.heading_deg, robot, maps, job.grid, cfg)
        payload = encode_plan(plan).encode()
    except StartInCollision as exc:
        return _failed(t0, "pose", list(job.start), str(exc))
    except (GoalInCollision, GoalUnreachable) as exc:
        return _failed(t0, "goal", list(job.goal), str(exc))
    except _HeadingError as exc:
        return _failed(t0, "goal.theta_deg", job.heading_deg, str(exc))
    except PlanningError as exc:
        return _failed(t0, "plan", None, str(exc))
    except Exception as exc:  # a bug or a map the planner cannot use: a reason, not a crash
        return _failed(t0, "plan", None, f"planning failed: {type(exc).__name__}: {exc}")
    return JobResult(payload, plan.duration_s, len(plan.waypoints),
                     time.perf_counter() - t0, result.method)


class _HeadingError(Exception):
    pass


def _turn_to(plan: Plan, heading_deg: float, robot: Any, maps: GaitMaps, grid: OccupancyGrid,
             cfg: PlannerConfig) -> Plan:
    """``plan`` ending with Turn-in-Place cycles to ``heading_deg``, checked as the planner
    checks its own turns (:func:`planner.pipeline.collisions`)."""
    last = plan.waypoints[-1]
    delta = (heading_deg - last.theta_deg + 180.0) % 360.0 - 180.0
    if abs(delta) < HEADING_TOLERANCE_DEG:
        return plan
    turn = tip_block(last.x_mm, last.y_mm, last.theta_deg, delta, last.t_s, maps, cfg.refine)
    wps = (*plan.waypoints, *turn)
    found = collisions(list(wps), BodyChecker(grid, Footprint.from_robot(robot)))
    if found:
        raise _HeadingError(f"the turn in place to {heading_deg:g} deg at the goal is not "
                            f"clear ({found[0][1]})")
    return Plan(plan.robot, plan.created, plan.map, wps)


def _failed(t0: float, field: str, value: Any, problem: str) -> JobResult:
    if isinstance(value, float) and not math.isfinite(value):
        value = None
    return JobResult(None, planning_s=time.perf_counter() - t0,
                     problems=(Problem(field, value, problem),))


def check_job(payload: bytes, robot: str, maps: dict[str, Any], max_bytes: int,
              max_waypoints: int) -> list[Problem]:
    """The daemon's intake checks (:func:`firmware_host.plan_intake.check_plan`) of one
    plan; the empty list when it passes."""
    from firmware_host.plan_intake import IntakeSettings, check_plan

    try:
        limits = PlanLimits.from_maps(GaitMaps.from_mapping(maps))
    except Exception as exc:
        return [Problem("maps", None, f"the robot's maps cannot be read: {exc}")]
    checked = check_plan(payload, IntakeSettings(robot=robot, limits=limits,
                                                 max_bytes=max_bytes,
                                                 max_waypoints=max_waypoints, mode="thread"))
    return [] if checked[0] == "ok" else list(checked[1])
