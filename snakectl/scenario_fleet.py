"""The fleet scenario: several robots on one map, their routes crossing, moving at once.

``snakectl scenario fleet`` plans each robot's route with the planner (the robot's own
name, the same maps), times the plans (:func:`time_plans`: the one place the fleet's
timing is decided — today the start times of the scenario file, ``--schedule file``), then
runs them all:

- in lockstep (:func:`run_fleet_lockstep`, the default): one process, one simulated clock,
  every body in one MuJoCo model (:class:`snakectl.fleet_lockstep.FleetLockstep`), each
  robot with its own daemon, drives and pose stream; each plan is uploaded at t = 0 and
  started at its start time over Zenoh, as an operator would;
- ``--realtime`` (:mod:`snakectl.scenario_fleet_processes`): every robot's CAN server,
  simulated robot and daemon in their own processes under one Zenoh router, the secure
  fleet profile on.

The result (:class:`FleetResult`) has each robot's result as a single scenario has it
(:class:`sim.scenario.ScenarioResult`), ``min_robot_distance_mm`` (the closest any two
robots' link rectangles came, over the trajectory samples, :mod:`sim.body_distance`),
``makespan_s`` (from the fleet's start to the last robot's plan done) and the checks:
each robot reached its goal, no link collision with the map, the bodies kept the
scenario's ``margin_mm`` apart, and the robots moved at the same time (makespan below
0.7 × the sum of the plans' durations alone).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from drivers import messages as m
from firmware_host.cycle import CycleMode
from firmware_host.lifecycle import LifecycleState as State
from gaits.maps import GaitMaps
from gaits.names import Gait
from gaits.robot import Robot
from gaits.table import JointTable
from planner.plan import Plan, encode_plan
from planner.schedule import ScheduleSettings
from planner.world import FleetScenario, FleetTask, OccupancyGrid
from sim.body_distance import min_body_distance_mm
from sim.robot import LockstepError
from sim.scenario import Clearance, ScenarioResult
from snakectl.fleet_lockstep import FleetLockstep
from snakectl.lockstep import Call
from snakectl.scenario import RunSettings, Track, gait_switches

#: makespan below this share of the plans' durations alone: the robots moved at once
CONCURRENCY = 0.7
#: how the plans are timed (:func:`time_plans`)
SCHEDULES = ("file", "fleet")


@dataclass(frozen=True)
class FleetPlan:
    """One robot's plan in the fleet: its description, task, the plan as it will run and
    when its ``start`` is sent (s from the fleet's start); ``solo_s``: the plan's duration
    as planned alone (before any wait a schedule puts in)."""

    robot: Robot
    task: FleetTask
    plan: Plan
    start_at_s: float
    solo_s: float

    @property
    def payload(self) -> bytes:
        return encode_plan(self.plan).encode()


def fleet_robots(robot: Robot, scenario: FleetScenario) -> list[Robot]:
    """The fleet's robots: ``robot``'s description under each task's name."""
    return [dataclasses.replace(robot, name=t.robot) for t in scenario.tasks]


def plan_fleet(scenario: FleetScenario, grid: OccupancyGrid, robots: Sequence[Robot],
               maps: GaitMaps, created: str, gaits: Sequence[Gait] | None = None
               ) -> list[FleetPlan]:
    """Each robot's plan from its start to its goal, by the planner, alone on the map;
    started at the scenario's ``start_after_s`` until :func:`time_plans` says otherwise.

    Raises:
        PlanningError: a route the planner cannot plan (naming why).
    """
    from planner.pipeline import PlannerConfig, plan_route

    out = []
    for robot, task in zip(robots, scenario.tasks, strict=True):
        config = PlannerConfig(gaits=tuple(gaits or robot.gaits))
        plan = plan_route(grid, robot, maps, task.start, task.goal, created, config).plan
        out.append(FleetPlan(robot, task, plan, task.start_after_s, plan.duration_s))
    return out


def time_plans(plans: Sequence[FleetPlan], how: str = "file",
               settings: ScheduleSettings | None = None) -> list[FleetPlan]:
    """The one place the fleet's plans are timed.

    - ``file``: each plan unchanged, started at its task's ``start_after_s`` (times chosen
      on the plans so that their bodies keep clear, see the scenario file); nothing here
      checks them — the run measures how close the bodies came.
    - ``fleet``: the fleet's schedule (:class:`planner.schedule.FleetSchedule`, of
      ``settings``, default ``config/fleet.toml``'s): every robot placed at its start, then
      each plan issued in the scenario's order, first come first served, all at t = 0; a
      plan that would meet a body issued before it gets a wait at its start (a ``hold``
      waypoint), and every robot is started at once.

    Raises:
        ValueError: an unknown ``how`` (naming the known ones).
        ScheduleConflict: ``fleet``: a plan that no wait clears (naming the robot in the way).
    """
    if how == "file":
        return [replace(p, start_at_s=p.task.start_after_s) for p in plans]
    if how == "fleet":
        from planner.schedule import FleetSchedule
        from snakectl.config import load_fleet_settings

        schedule = FleetSchedule(plans[0].robot, settings or load_fleet_settings())
        for p in plans:
            schedule.place(p.robot.name, p.task.start, p.robot)
        return [replace(p, plan=schedule.issue(p.robot.name, p.plan, 0.0, p.robot),
                        start_at_s=0.0) for p in plans]
    raise ValueError(f"schedule {how!r}: unknown; known: {', '.join(SCHEDULES)}")


@dataclass
class FleetResult:
    """A fleet run (module doc). :meth:`to_mapping` is ``snakectl scenario fleet --json``."""

    scenario: str
    schedule: str
    robots: dict[str, ScenarioResult]
    start_at_s: dict[str, float]
    done_at_s: dict[str, float | None]
    solo_s: dict[str, float]
    min_robot_distance_mm: float
    closest: dict[str, Any]
    margin_mm: float
    sim_time_s: float
    wall_time_s: float
    runner: str
    robot_contacts: int | None = None  # body steps with two robots touching (lockstep)
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def makespan_s(self) -> float | None:
        """From the fleet's start to the last plan done (None: one was not done)."""
        done = list(self.done_at_s.values())
        return None if None in done else max(d for d in done if d is not None)

    def checks(self) -> dict[str, bool]:
        span = self.makespan_s
        return {
            "all_reached": all(r.reached for r in self.robots.values()),
            "no_link_collision": all(r.collisions == 0 for r in self.robots.values()),
            "bodies_kept_margin": self.min_robot_distance_mm >= self.margin_mm,
            "moved_at_once": span is not None
            and span < CONCURRENCY * sum(self.solo_s.values()),
        }

    @property
    def passed(self) -> bool:
        return all(self.checks().values())

    def to_mapping(self, trajectories: bool = True) -> dict[str, Any]:
        span = self.makespan_s
        robots = {}
        for name, r in self.robots.items():
            d = r.to_mapping() if trajectories else r.summary()
            d["end"], d["plan_duration_s"] = r.end, round(r.plan_duration_s, 3)
            d["start_at_s"] = round(self.start_at_s[name], 3)
            done = self.done_at_s[name]
            d["done_at_s"] = None if done is None else round(done, 3)
            d["solo_plan_s"] = round(self.solo_s[name], 3)
            robots[name] = d
        out = {
            "scenario": self.scenario, "runner": self.runner, "schedule": self.schedule,
            "robots": robots,
            "min_robot_distance_mm": round(self.min_robot_distance_mm, 2),
            "closest": self.closest, "margin_mm": self.margin_mm,
            "makespan_s": None if span is None else round(span, 3),
            "solo_plans_sum_s": round(sum(self.solo_s.values()), 3),
            "concurrency_limit": CONCURRENCY,
            "sim_time_s": round(self.sim_time_s, 3), "wall_time_s": round(self.wall_time_s, 3),
            "checks": self.checks(), "passed": self.passed,
        }
        if self.robot_contacts is not None:
            out["robot_contact_steps"] = self.robot_contacts
        return out | self.extra


def closest_approach(results: Mapping[str, ScenarioResult], width_mm: float
                     ) -> tuple[float, dict[str, Any]]:
    """The least distance between any two robots' link rectangles over their trajectory
    samples (taken at the same instants), and where: the pair, the time."""
    best, where = math.inf, {}
    for a, b in itertools.combinations(results, 2):
        ta, tb = results[a].trajectory, results[b].trajectory
        n = min(len(ta), len(tb))
        if n == 0:
            continue
        d, k = min_body_distance_mm([s.links_xy_mm for s in ta[:n]],
                                    [s.links_xy_mm for s in tb[:n]], width_mm)
        if d < best:
            best, where = d, {"robots": [a, b], "t_s": round(ta[k].t_s, 3)}
    return best, where


def fleet_time_limit(plans: Sequence[FleetPlan]) -> float:
    """The default time limit: the latest start plus 2.5 × its plan plus 60 s."""
    return max(p.start_at_s + 2.5 * p.plan.duration_s + 60.0 for p in plans)


def run_fleet_lockstep(scenario: FleetScenario, grid: OccupancyGrid,
                       plans: Sequence[FleetPlan], tables: Mapping[Gait, JointTable],
                       maps: GaitMaps, eds: str | os.PathLike[str], settings: RunSettings,
                       schedule: str = "file",
                       progress: Callable[[float, float, str], None] | None = None
                       ) -> FleetResult:
    """Run the fleet's plans in lockstep (module doc) on rigs like ``settings.rig`` (each
    robot its own seed: ``seed + k``), each body at its plan's first waypoint.

    ``progress(sim_time_s, time_limit_s, text)`` is called every 10 s of simulated time.

    Raises:
        LockstepError: frames or poses did not arrive, or a daemon refused its plan.
        SimulationError: the bodies start touching each other.
    """
    wall0 = time.perf_counter()
    s = settings
    rigs = []
    for k, p in enumerate(plans):
        w0 = p.plan.waypoints[0]
        rigs.append(replace(s.rig, robot=replace(s.rig.robot, seed=s.rig.robot.seed + k,
                                                 start=(w0.x_mm, w0.y_mm, w0.theta_deg))))
    names = [p.robot.name for p in plans]
    with FleetLockstep([p.robot for p in plans], tables, maps, eds, rigs) as fleet:
        fleet.publish_first_poses()
        uploads = [rig.call(rig.keys.plan, p.payload) for rig, p in zip(fleet.rigs, plans,
                                                                        strict=True)]
        for rig, call in zip(fleet.rigs, uploads, strict=True):
            rig.await_request(call)
        fleet.cycle()  # stores the plans
        for name, call in zip(names, uploads, strict=True):
            reply = call.result(m.PlanReply)
            if not reply.accepted:
                raise LockstepError(f"{name}'s daemon rejected its plan: {reply.reasons}")
        return _run(fleet, scenario, grid, plans, s, schedule, wall0, progress)


def _run(fleet: FleetLockstep, scenario: FleetScenario, grid: OccupancyGrid,
         plans: Sequence[FleetPlan], s: RunSettings, schedule: str, wall0: float,
         progress: Callable[[float, float, str], None] | None) -> FleetResult:
    """Cycle every robot until all plans are done, the time limit, or a second after a
    robot's fault; start each plan at its time."""
    names = [p.robot.name for p in plans]
    width = plans[0].robot.body_width_mm
    clear = Clearance(grid.blocked, grid.resolution_mm, grid.origin_mm, 0.5 * width)
    tracks = [Track(clear) for _ in plans]
    gaits: list[list[tuple[str | None, CycleMode]]] = [[] for _ in plans]
    done_at: list[float | None] = [None] * len(plans)
    starts: list[Call | None] = [None] * len(plans)
    fault_at: float | None = None
    end = "time_limit"
    contacts, next_progress = 0, 10.0
    while fleet.t_s < s.time_limit_s - 1e-9:
        t = fleet.t_s
        for k, (rig, p) in enumerate(zip(fleet.rigs, plans, strict=True)):
            if starts[k] is None and p.start_at_s <= t + 1e-9:
                call = rig.call(rig.keys.cmd, m.encode(m.Command(cmd="start")))
                rig.await_request(call)
                starts[k] = call
        recs = fleet.cycle()
        t_new = fleet.t_s
        if fleet.world.robot_contacts():
            contacts += 1
        for k, (rig, rec) in enumerate(zip(fleet.rigs, recs, strict=True)):
            gaits[k].append((rec.gait, rec.mode))
            tracks[k].sample(t_new, rig.sim, rec, s)
            if rec.mode is CycleMode.DONE and done_at[k] is None and starts[k] is not None:
                done_at[k] = t_new
            if rec.state is State.FAULT and fault_at is None:
                fault_at = t_new
        if progress is not None and t_new >= next_progress - 1e-9:
            next_progress += 10.0
            progress(t_new, s.time_limit_s, " ".join(
                f"{n}:{'done' if d is not None else 'on'}" for n, d in zip(names, done_at,
                                                                         strict=True)))
        if all(d is not None for d in done_at):
            end = "goal"
            break
        if fault_at is not None and t_new - fault_at >= 1.0:
            end = "fault"
            break
    results = {}
    for k, (rig, p) in enumerate(zip(fleet.rigs, plans, strict=True)):
        tracks[k].last(fleet.t_s, rig.sim)
        started = starts[k]
        if started is not None and not started.result(m.CommandReply).ok:
            raise LockstepError(f"{p.robot.name}'s daemon refused start")
        x, y, _ = rig.sim.physics.pose_mm_deg
        err = math.hypot(x - p.task.goal[0], y - p.task.goal[1])
        ctl = rig.controller
        mine = ("goal" if done_at[k] is not None else
                "fault" if ctl.fault_history else end)
        results[p.robot.name] = ScenarioResult(
            reached=err <= s.goal_tolerance_mm, final_error_mm=err,
            collisions=tracks[k].collisions, min_clearance_mm=tracks[k].min_clear,
            sim_time_s=done if (done := done_at[k]) is not None else fleet.t_s,
            wall_time_s=time.perf_counter() - wall0, gait_switches=gait_switches(gaits[k]),
            trajectory=tracks[k].samples, series=tracks[k].series, end=mine,
            end_detail="; ".join(ctl.fault_history), plan_duration_s=p.plan.duration_s,
            fixes=rig.sim.poses.counts(), paused_uncertain_s=ctl.uncertain_s)
    dmin, where = closest_approach(results, width)
    return FleetResult(
        scenario=scenario.name, schedule=schedule, robots=results,
        start_at_s={p.robot.name: p.start_at_s for p in plans},
        done_at_s=dict(zip(names, done_at, strict=True)),
        solo_s={p.robot.name: p.solo_s for p in plans}, min_robot_distance_mm=dmin,
        closest=where, margin_mm=scenario.margin_mm, sim_time_s=fleet.t_s,
        wall_time_s=time.perf_counter() - wall0, runner="lockstep", robot_contacts=contacts,
        extra={"cpu_time_s": round(time.process_time(), 1)})


def planned_min_distance_mm(plans: Sequence[FleetPlan], step_s: float = 0.25
                            ) -> float:
    """How close the plans, as timed, bring two straight bodies (link rectangles along each
    planned pose, waypoints interpolated linearly): what the timing promises, before any
    robot moves."""
    if not plans:
        return math.inf
    end = max(p.start_at_s + p.plan.duration_s for p in plans)
    times = np.arange(0.0, end + step_s, step_s)
    width = plans[0].robot.body_width_mm
    chains = [_planned_chains(p, times) for p in plans]
    return min((min_body_distance_mm(a, b, width)[0]
                for a, b in itertools.combinations(chains, 2)), default=math.inf)


def _planned_chains(p: FleetPlan, times: np.ndarray) -> list[np.ndarray]:
    """The straight body (14 points along the heading, the body's length) of the plan at
    each of ``times`` (its start pose before ``start_at_s``, its last after its end)."""
    w = p.plan.waypoints
    t = np.array([x.t_s for x in w]) - w[0].t_s + p.start_at_s
    x = np.interp(times, t, [v.x_mm for v in w])
    y = np.interp(times, t, [v.y_mm for v in w])
    th = np.interp(times, t, np.unwrap(np.radians([v.theta_deg for v in w])))
    s = np.linspace(-0.5, 0.5, p.robot.link_count + 1) * p.robot.body_length_mm
    return list(np.stack([x[:, None] + s * np.cos(th)[:, None],
                          y[:, None] + s * np.sin(th)[:, None]], axis=2))


__all__ = ["CONCURRENCY", "SCHEDULES", "FleetPlan", "FleetResult",
           "closest_approach", "fleet_robots", "fleet_time_limit", "plan_fleet",
           "planned_min_distance_mm", "run_fleet_lockstep", "time_plans"]
