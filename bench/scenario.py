"""Scenario benchmark: each scenario planned and run whole on the simulated robot, in
lockstep on the simulated clock at the robot's rate (100 Hz). Prints one JSON object: per
scenario the simulated time, the wall time, their ratio, the process's CPU time, the cost
of a control cycle (wall and CPU, ms), the final error, whether the goal was reached,
collisions and why the run ended. The aim is a ratio of 10 or more: a whole scenario in
minutes.

    python bench/scenario.py [--scenario NAME ...] [--time-limit S] [--out DIR]
                             [--can-interface lockstep|virtual] [--pose-session shared|own]
                             [--compare] [--world mujoco|articulated]

``--compare`` runs each scenario twice, as before and after the lockstep bus: python-can's
``virtual`` bus with the robot's poses on a Zenoh session of its own (``before``), then the
defaults, ``lockstep`` bus and poses on the daemon's session (``after``); it prints both
side by side with the speed-up and whether the two runs are the same, bit for bit. The CPU
time is the figure to compare on a shared machine (the wall time counts the others' load).
``--out`` also writes each run's JSON result and its picture (Figures 5 and 6) there.
Full runs take a minute or two each in the default world (MuJoCo: 450–850 s of planned
motion), several in the shape-centric one (1340–2050 s).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

# bench/ holds can.py and planner.py: keep this folder off the import path so that
# "import can" and "import planner" find python-can and the project's planner
_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]
sys.path.append(str(Path(_here).parent))

from gaits.table_store import tables_for  # noqa: E402
from planner.pipeline import plan_route  # noqa: E402
from planner.plan import encode_plan  # noqa: E402
from sim.assembly import SimRobotConfig, WorldSettings  # noqa: E402
from sim.world import DEFAULT_WORLD, ROBOT_WORLDS  # noqa: E402
from snakectl.commands._sim_common import world_arg  # noqa: E402
from snakectl.config import REPO_ROOT, WORLD_MAP_FILES, load_robot  # noqa: E402
from snakectl.lockstep import RigSettings, rig_daemon_config  # noqa: E402
from snakectl.mapfiles import load_gait_maps, load_scenario, scenario_names  # noqa: E402
from snakectl.scenario import RunSettings, body_every, run_lockstep  # noqa: E402

BEFORE = {"can_interface": "virtual", "pose_session": "own"}
AFTER = {"can_interface": "lockstep", "pose_session": "shared"}


def run_one(robot: Any, grid: Any, plan: Any, goal: Any, tables: Any, maps: Any, limit: float,
            setup: dict[str, str], world: WorldSettings) -> tuple[dict[str, Any], Any]:
    """One lockstep run in ``world`` on the CAN interface and pose session of ``setup``;
    its figures and its result."""
    cpu0 = time.process_time()
    rate = robot.control_rate_hz
    rig = RigSettings(robot=SimRobotConfig(body_every=body_every(rate), world=world),
                      daemon=rig_daemon_config().replace(rate_hz=rate,
                                                         can_interface=setup["can_interface"]),
                      pose_session=setup["pose_session"])
    res = run_lockstep(robot, grid, plan, encode_plan(plan).encode(), goal, tables, maps,
                       REPO_ROOT / "config" / "snake_servo.eds",
                       RunSettings(time_limit_s=limit, rig=rig))
    cpu = time.process_time() - cpu0
    s = res.summary()
    cycles = max(round(res.sim_time_s * robot.control_rate_hz), 1)
    return {**setup,
            "sim_time_s": s["sim_time_s"], "wall_time_s": s["wall_time_s"],
            "ratio": s["speedup"], "cpu_time_s": round(cpu, 3),
            "cpu_ratio": round(res.sim_time_s / cpu, 2) if cpu else None,
            "wall_ms_per_cycle": round(1e3 * res.wall_time_s / cycles, 3),
            "cpu_ms_per_cycle": round(1e3 * cpu / cycles, 3),
            "final_error_mm": s["final_error_mm"],
            "reached": s["reached"], "collisions": s["collisions"],
            "min_clearance_mm": s["min_clearance_mm"], "gait_switches": s["gait_switches"],
            "plan_duration_s": s["plan_duration_s"], "end": s["end"]}, res


def _same_run(a: Any, b: Any) -> bool:
    return a.sim_time_s == b.sim_time_s and len(a.trajectory) == len(b.trajectory) and all(
        bool((x.links_xy_mm == y.links_xy_mm).all()) for x, y in zip(a.trajectory, b.trajectory,
                                                                      strict=True))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", action="append", help="default: all three")
    ap.add_argument("--time-limit", type=float, metavar="S",
                    help="simulated seconds (default 2.5 × the plan's duration + 60 s)")
    ap.add_argument("--can-interface", choices=("lockstep", "virtual"), default="lockstep")
    ap.add_argument("--pose-session", choices=("shared", "own"), default="shared")
    ap.add_argument("--compare", action="store_true",
                    help="run before (virtual bus, own pose session) and after (the defaults)")
    ap.add_argument("--world", type=world_arg("--world", ROBOT_WORLDS), default=DEFAULT_WORLD,
                    help="the world the body moves in (default: the simulated robot's, mujoco)")
    ap.add_argument("--out", metavar="DIR")
    args = ap.parse_args()
    robot = load_robot()
    maps = load_gait_maps(WORLD_MAP_FILES[args.world])
    world = WorldSettings(args.world)
    t0 = time.perf_counter()
    tables = tables_for(robot)
    out: dict[str, Any] = {"tables_s": round(time.perf_counter() - t0, 2),
                           "rate_hz": robot.control_rate_hz, "world": args.world,
                           "scenarios": {}}
    setup = {"can_interface": args.can_interface, "pose_session": args.pose_session}
    for name in args.scenario or scenario_names():
        sc, grid = load_scenario(name)
        plan = plan_route(grid, robot, maps, sc.start, sc.goal,
                          datetime.now(UTC).isoformat(timespec="seconds")).plan
        limit = args.time_limit or 2.5 * plan.duration_s + 60.0
        if args.compare:
            before, res_before = run_one(robot, grid, plan, sc.goal, tables, maps, limit, BEFORE,
                                         world)
            after, res = run_one(robot, grid, plan, sc.goal, tables, maps, limit, AFTER, world)
            entry: dict[str, Any] = {
                "before": before, "after": after,
                "speedup_wall": round(before["wall_time_s"] / after["wall_time_s"], 2),
                "speedup_cpu": round(before["cpu_time_s"] / after["cpu_time_s"], 2),
                "same_run": _same_run(res_before, res)}
        else:
            entry, res = run_one(robot, grid, plan, sc.goal, tables, maps, limit, setup, world)
        out["scenarios"][name] = entry
        print(f"{name}: {json.dumps(entry)}", file=sys.stderr)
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
