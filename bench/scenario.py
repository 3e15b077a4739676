"""Scenario benchmark: each scenario planned and run whole on the simulated robot, in
lockstep on the simulated clock at the robot's rate (100 Hz). Prints one JSON object: per
scenario the simulated time, the wall time, their ratio, the final error, whether the goal
was reached, collisions and why the run ended. Goal of the issue: ratio ≥ 10.

    python bench/scenario.py [--scenario NAME ...] [--time-limit S] [--out DIR]

``--out`` also writes each run's JSON result and its picture (Figures 5 and 6) there.
Full runs take minutes each (740–1240 s of planned motion, 3–5× faster than real time on a
shared 2-core machine).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path

# bench/ holds can.py and planner.py: keep this folder off the import path so that
# "import can" and "import planner" find python-can and the project's planner
_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]
sys.path.append(str(Path(_here).parent))

from gaits.table import table_for  # noqa: E402
from planner.pipeline import plan_route  # noqa: E402
from planner.plan import encode_plan  # noqa: E402
from snakectl.config import REPO_ROOT, load_robot  # noqa: E402
from snakectl.mapfiles import load_gait_maps, load_scenario, scenario_names  # noqa: E402
from snakectl.scenario import RunSettings, run_lockstep  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", action="append", help="default: all three")
    ap.add_argument("--time-limit", type=float, metavar="S",
                    help="simulated seconds (default 2.5 × the plan's duration + 60 s)")
    ap.add_argument("--out", metavar="DIR")
    args = ap.parse_args()
    robot = load_robot()
    maps = load_gait_maps(REPO_ROOT / "maps" / "articulated.json")
    t0 = time.perf_counter()
    tables = {g: table_for(g, robot) for g in ("tip", "rectilinear")}
    out: dict[str, object] = {"tables_s": round(time.perf_counter() - t0, 2),
                              "rate_hz": robot.control_rate_hz, "scenarios": {}}
    for name in args.scenario or scenario_names():
        sc, grid = load_scenario(name)
        plan = plan_route(grid, robot, maps, sc.start, sc.goal,
                          datetime.now(UTC).isoformat(timespec="seconds")).plan
        limit = args.time_limit or 2.5 * plan.duration_s + 60.0
        res = run_lockstep(robot, grid, plan, encode_plan(plan).encode(), sc.goal, tables,
                           maps, REPO_ROOT / "config" / "snake_servo.eds",
                           RunSettings(time_limit_s=limit, rate_hz=robot.control_rate_hz))
        s = res.summary()
        out["scenarios"][name] = {  # type: ignore[index]
            "sim_time_s": s["sim_time_s"], "wall_time_s": s["wall_time_s"],
            "ratio": s["speedup"], "final_error_mm": s["final_error_mm"],
            "reached": s["reached"], "collisions": s["collisions"],
            "min_clearance_mm": s["min_clearance_mm"], "gait_switches": s["gait_switches"],
            "plan_duration_s": s["plan_duration_s"], "end": s["end"]}
        print(f"{name}: {json.dumps(out['scenarios'][name])}", file=sys.stderr)  # type: ignore[index]
        if args.out:
            from snakectl.plots.scenario import draw_scenario

            d = Path(args.out)
            d.mkdir(parents=True, exist_ok=True)
            (d / f"{name}.json").write_text(json.dumps(res.to_mapping()))
            draw_scenario(grid, plan, res, sc.start, sc.goal, str(d / f"{name}.png"), name)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
