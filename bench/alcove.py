"""The alcove scenario with each turning gait as the robot's only one: which reach the goal,
with what clearance and in what time (docs/turning.md, "The alcove").

For each turning gait G: the plan of ``snakectl plan --scenario alcove --turning-gait G``
(the robot's gaits Rectilinear and G). Where the planner finds no collision-free plan, the
Turn-in-Place plan is run with each of its turns made by G instead (the same spot and
heading change, G's own cycles by its map, the crawls after it later by the difference;
unchecked: ``planned`` is false). Each plan is run whole in the MuJoCo world by
``snakectl scenario alcove --world mujoco --json`` (``--turning-gait G``, or ``--plan``
with the substituted plan), one after another. Prints one JSON object (``--out FILE``
also writes it): per gait whether it was planned, the swept circle and the free circle at
its first turn, the plan's duration and the run's result (reached, final error, minimum
clearance, link collisions, simulated time), each run at most :data:`MAX_RUN_S` simulated.

    python bench/alcove.py [--gait NAME ...] [--out FILE] [--keep DIR]

Minutes per gait (about 170–260 s simulated each).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]
sys.path.append(str(Path(_here).parent))

from gaits.names import TURNING_GAITS, Gait  # noqa: E402
from planner.errors import PlanningError  # noqa: E402
from planner.footprint import BodyChecker, Footprint  # noqa: E402
from planner.pipeline import PlannerConfig, plan_route  # noqa: E402
from planner.plan import Plan, Waypoint, encode_plan  # noqa: E402
from planner.refine import SWEPT_RADIUS_MM, RefineConfig, TurnChoice, tip_block  # noqa: E402
from snakectl.config import REPO_ROOT, load_robot  # noqa: E402
from snakectl.mapfiles import load_gait_maps, load_scenario  # noqa: E402

SCENARIO = "alcove"
CREATED = "2026-01-01T00:00:00+00:00"


def substituted(plan: Plan, gait: Gait, maps: Any) -> Plan:
    """``plan`` with each run of Turn-in-Place waypoints replaced by ``gait``'s cycles turning
    as far from the same pose, in place; every later waypoint later by the difference in
    time."""
    cfg = RefineConfig(turning=TurnChoice((gait,)))
    out: list[Waypoint] = [plan.waypoints[0]]
    shift, i, wps = 0.0, 1, plan.waypoints
    while i < len(wps):
        if wps[i].gait != Gait.TIP:
            w = wps[i]
            out.append(Waypoint(w.t_s + shift, w.x_mm, w.y_mm, w.theta_deg, w.gait, w.param))
            i += 1
            continue
        j = i
        while j < len(wps) and wps[j].gait == Gait.TIP:
            j += 1
        before, last = out[-1], wps[j - 1]
        block = tip_block(before.x_mm, before.y_mm, before.theta_deg,
                          last.theta_deg - wps[i - 1].theta_deg, before.t_s, maps, cfg)
        # in place: the tracker turns a turning gait by its heading alone, and its map's
        # drift (the Omega Turn's: a 3 m circle for 180°) would put the waypoints in the walls
        block = [Waypoint(w.t_s, before.x_mm, before.y_mm, w.theta_deg, w.gait, w.param)
                 for w in block]
        out += block
        shift = (block[-1].t_s if block else before.t_s) - last.t_s
        i = j
    return Plan(plan.robot, plan.created, plan.map, tuple(out))


#: the longest a run may last, simulated s: the scenario's own limit (2.5 × the plan + 60 s)
#: unless the plan is longer than this allows (the Omega Turn's turn, timed by its map)
MAX_RUN_S = 600.0


def run(gait: Gait, plan_file: Path | None, keep: Path, limit_s: float | None
        ) -> dict[str, Any]:
    cmd = [sys.executable, "-m", "snakectl", "scenario", SCENARIO, "--world", "mujoco",
           "--json", "--plot", str(keep / f"alcove_{gait}.png")]
    cmd += ["--plan", str(plan_file)] if plan_file else ["--turning-gait", str(gait)]
    if limit_s is not None:
        cmd += ["--time-limit", f"{limit_s:g}"]
    p = subprocess.run(cmd, capture_output=True, text=True, check=False,
                       env=dict(os.environ, MPLBACKEND="Agg"))
    if p.returncode not in (0, 1):
        raise RuntimeError(f"{gait}: exit {p.returncode}\n{p.stderr[-2000:]}")
    doc = json.loads(p.stdout)
    (keep / f"alcove_{gait}.json").write_text(p.stdout, encoding="utf-8")
    return {k: doc[k] for k in ("reached", "final_error_mm", "collisions", "min_clearance_mm",
                                "sim_time_s", "gait_switches")}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gait", action="append", choices=[str(g) for g in TURNING_GAITS])
    ap.add_argument("--out", metavar="FILE")
    ap.add_argument("--keep", metavar="DIR", help="each run's JSON and picture (default: a "
                    "temporary directory)")
    args = ap.parse_args()
    robot = load_robot()
    maps = load_gait_maps(REPO_ROOT / "maps" / "mujoco.json")
    sc, grid = load_scenario(SCENARIO)
    checker = BodyChecker(grid, Footprint.from_robot(robot))
    tip_plan = plan_route(grid, robot, maps, sc.start, sc.goal, CREATED).plan
    keep = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="alcove_"))
    keep.mkdir(parents=True, exist_ok=True)
    rows = {}
    for name in args.gait or [str(g) for g in TURNING_GAITS]:
        gait = Gait(name)
        try:
            plan = plan_route(grid, robot, maps, sc.start, sc.goal, CREATED,
                              PlannerConfig(gaits=(Gait.RECTILINEAR, gait))).plan
            planned, why, plan_file = True, "", None
        except PlanningError as exc:
            plan = substituted(tip_plan, gait, maps)
            planned, why = False, str(exc)
            plan_file = keep / f"alcove_{gait}.plan.json"
            plan_file.write_text(encode_plan(plan, indent=1) + "\n", encoding="utf-8")
        turns = [w for w in plan.waypoints[1:] if w.gait != Gait.RECTILINEAR]
        first = turns[0]
        row: dict[str, Any] = {
            "planned": planned, "no_plan_because": why,
            "swept_radius_mm": SWEPT_RADIUS_MM[gait],
            "free_circle_at_first_turn_mm": round(checker.clearance_mm(first.x_mm, first.y_mm), 1),
            "turn_cycles": len(turns), "param": round(first.param, 4),
            "plan_duration_s": round(plan.duration_s, 1)}
        print(f"alcove {gait}: {'planned' if planned else 'no plan, substituted'}, running",
              file=sys.stderr, flush=True)
        limit = 2.5 * plan.duration_s + 60.0
        row["time_limit_s"] = round(min(limit, MAX_RUN_S), 1)
        row.update(run(gait, plan_file, keep, MAX_RUN_S if limit > MAX_RUN_S else None))
        rows[name] = row
        print(f"  {json.dumps(row)}", file=sys.stderr, flush=True)
    out = {"scenario": SCENARIO, "world": "mujoco", "maps": "maps/mujoco.json",
           "measured": datetime.now(UTC).isoformat(timespec="seconds"), "gaits": rows}
    text = json.dumps(out, indent=1)
    if args.out:
        Path(args.out).write_text(text + "\n", encoding="utf-8")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
