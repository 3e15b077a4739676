"""Planner benchmark: per scenario, the planning time of each pass, the plan's duration, and its
ratio to a lower bound. Prints one JSON object.

Lower bound (the issue's definition): shortest collision-free path length ÷ the fastest
Rectilinear speed + that path's total heading change ÷ the fastest Turn-in-Place rate. The
shortest path is the heading lattice searched for length alone (no turn penalty, no clearance
preference, no tracking margin), then simplified by line of sight — the shortest path this
planner's own collision test admits, which is close to, not exactly, the true shortest path.

    python bench/planner.py [--repeats N] [--maps FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from itertools import pairwise
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.footprint import BodyChecker, Footprint
from planner.pipeline import plan_route
from planner.seed import SeedCosts, plan_seed, shortcut
from snakectl.config import load_robot
from snakectl.mapfiles import load_gait_maps, load_scenario, scenario_names


def lower_bound(grid, robot, maps, start, goal) -> dict:
    checker = BodyChecker(grid, Footprint.from_robot(robot))
    v_max = max(float(maps.rectilinear.evaluate(k)[0]) for k in
                (maps.rectilinear.param_min, 0.0, maps.rectilinear.param_max))
    w_lo, w_hi = maps.tip.omega_range()
    w_max = max(abs(w_lo), abs(w_hi))
    seed = plan_seed(checker, start, goal, SeedCosts(v_max, 1e3, 0.0, clearance_weight=0.0))
    v = shortcut(seed.vertices(), start[2], checker)
    length = sum(math.hypot(*(b - a)) for a, b in pairwise(v))
    heads = [start[2]] + [math.degrees(math.atan2(*(b - a)[::-1]))
                          for a, b in pairwise(v)]
    turn = sum(abs((b - a + 180) % 360 - 180) for a, b in pairwise(heads))
    return {"shortest_path_mm": round(length, 1), "heading_change_deg": round(turn, 1),
            "lower_bound_s": round(length / v_max + turn / w_max, 2)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--maps", default=None)
    args = ap.parse_args()
    robot = load_robot()
    maps = load_gait_maps(args.maps)
    out = {"maps_model": maps.tip.model, "repeats": args.repeats, "scenarios": {}}
    for name in scenario_names():
        sc, grid = load_scenario(name)
        runs = [plan_route(grid, robot, maps, sc.start, sc.goal, "2026-01-01T00:00:00+00:00",
                           clock=time.perf_counter) for _ in range(args.repeats)]
        r = runs[-1]
        keys = sorted({k for x in runs for k in x.pass_times_s})
        times = {k: round(statistics.median(x.pass_times_s.get(k, 0.0) for x in runs), 3)
                 for k in keys}
        lb = lower_bound(grid, robot, maps, sc.start, sc.goal)
        out["scenarios"][name] = {
            "planning_time_s": times,
            "plan_duration_s": round(r.plan.duration_s, 2),
            "plan_length_mm": round(r.plan.length_mm, 1),
            "gait_switches": r.plan.gait_switches,
            "method": r.method,
            "tracking_margin_mm": r.tracking_margin_mm,
            **lb,
            "duration_ratio": round(r.plan.duration_s / lb["lower_bound_s"], 3),
            "goal_under_2_s": times["total_s"] < 2.0,
            "ratio_under_1_3": r.plan.duration_s / lb["lower_bound_s"] <= 1.3,
        }
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
