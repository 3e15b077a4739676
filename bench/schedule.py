"""The fleet schedule's check: how long a new plan takes to check against 3 and 10 issued
plans on the rooms map. Prints one JSON object.

Robots with tasks in the rooms building (``scenarios/rooms``): for robot i a start and a
goal drawn at random (seeded) where the body fits with room to turn (the free circle of
the swept disc), planned by the planner with the robot's maps (``plan_route``, as the
service plans), then issued to the schedule in order, all from t = 0 — a plan that no wait
clears (another robot parked on its route) is drawn again. The plan checked is one more
robot's. Each check is :meth:`planner.schedule.FleetSchedule.delay_for` (the wait it finds
is printed): the wall time and the process' CPU time, the median of ``--repeats``, with
the load average beside them (the machine is shared).

    python bench/schedule.py [--repeats 3] [--counts 3,10] [--seed 1] [--plans-cache FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.errors import PlanningError
from planner.footprint import BodyChecker, Footprint
from planner.pipeline import plan_route
from planner.plan import Plan, decode_plan, encode_plan
from planner.schedule import FleetSchedule, ScheduleConflict
from snakectl.config import load_fleet_settings, load_robot
from snakectl.mapfiles import load_gait_maps, load_scenario


def draw_task(rng: np.random.Generator, checker: BodyChecker, grid) -> tuple:
    """A start pose and a goal where the body fits and can turn."""
    x0, x1, y0, y1 = grid.extent_mm
    out = []
    while len(out) < 2:
        x, y = rng.uniform(x0 + 500, x1 - 500), rng.uniform(y0 + 500, y1 - 500)
        if checker.clearance_mm(x, y) > 500.0:
            out.append((float(x), float(y)))
    (sx, sy), goal = out
    return (sx, sy, float(rng.choice([0.0, 90.0, 180.0, -90.0]))), goal


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--plans-cache", default="out/bench_schedule_plans.json", metavar="FILE",
                    help="the plans drawn, kept to time the checks again without planning "
                    "('' : none)")
    ap.add_argument("--counts", default="3,10", help="issued plans to check against")
    args = ap.parse_args()
    counts = sorted(int(c) for c in args.counts.split(","))
    robot = load_robot()
    maps = load_gait_maps(None)
    _sc, grid = load_scenario("rooms")
    settings = load_fleet_settings()
    rng = np.random.default_rng(args.seed)
    checker = BodyChecker(grid, Footprint.from_robot(robot))
    out: dict[str, Any] = {
        "map": "rooms", "repeats": args.repeats, "seed": args.seed,
        "settings": {"tracking_error_mm": settings.tracking_error_mm,
                     "margin_mm": settings.margin_mm, "step_s": settings.step_s,
                     "max_delay_s": settings.max_delay_s}, "checks": {}}
    plans: list[Plan] = []
    planning_s = []
    cache = Path(args.plans_cache) if args.plans_cache else None
    drawn: list[Plan] = []  # every plan made, in order (the cache: the same draws again)
    cached = ([decode_plan(t) for t in json.loads(cache.read_text())[str(args.seed)]]
              if cache is not None and cache.is_file()
              and str(args.seed) in json.loads(cache.read_text()) else [])

    def plan_one() -> Plan:
        if cached:
            drawn.append(cached.pop(0))
            return drawn[-1]
        while True:
            start, goal = draw_task(rng, checker, grid)
            t0 = time.perf_counter()
            try:
                p = plan_route(grid, robot, maps, start, goal, "2026-01-01T00:00:00+00:00").plan
            except PlanningError:
                continue
            planning_s.append(time.perf_counter() - t0)
            drawn.append(p)
            return p

    for n in counts:
        sched = FleetSchedule(robot, settings)
        waits, redrawn = [], 0
        for i in range(n):
            while True:
                if i >= len(plans):
                    plans.append(plan_one())
                try:
                    issued = sched.issue(f"r{i}", plans[i], 0.0)
                    break
                except ScheduleConflict:
                    plans[i] = plan_one()
                    redrawn += 1
            waits.append(round(issued.duration_s - plans[i].duration_s, 2))
        nxt = plans[n] if n < len(plans) else plan_one()
        if n >= len(plans):
            plans.append(nxt)
        wall, cpu = [], []
        for _ in range(args.repeats):
            w0, c0 = time.perf_counter(), time.process_time()
            try:
                wait: float | str = sched.delay_for(f"r{n}", nxt, 0.0)
            except ScheduleConflict as exc:
                wait = f"refused: {exc}"
            wall.append(time.perf_counter() - w0)
            cpu.append(time.process_time() - c0)
        out["checks"][str(n)] = {
            "issued": n, "plan_duration_s": round(nxt.duration_s, 1),
            "issued_durations_s": [round(plans[i].duration_s, 1) for i in range(n)],
            "check_wall_s": round(statistics.median(wall), 4),
            "check_cpu_s": round(statistics.median(cpu), 4), "wait_found_s": wait,
            "waits_of_the_issued_s": waits, "redrawn": redrawn,
            "load_average": [round(x, 2) for x in os.getloadavg()]}
    out["planning_s_median"] = (round(statistics.median(planning_s), 2) if planning_s
                                else "cached")
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        old = json.loads(cache.read_text()) if cache.is_file() else {}
        cache.write_text(json.dumps(old | {str(args.seed): [encode_plan(p) for p in drawn]}))
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
