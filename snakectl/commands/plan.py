"""``snakectl plan``: plan a multi-gait route on an occupancy map and print it.

    snakectl plan --scenario rooms --json --out plan.json --plot plan.png
    snakectl plan --map scenarios/rooms.yaml --start 2000,800,90 --goal 10000,7000

Coordinates in mm, heading in degrees. ``--maps`` takes a control-to-action map set (JSON with
both gaits) or a directory with ``tip.json`` and ``rectilinear.json``; the default is the
robot's own, the maps of the world it runs in (``--world``): ``maps/mujoco.json``,
regressed from the rigid-body world the simulated robot runs in by default, or
``maps/articulated.json`` for the articulated shape-centric model — at the robot's gait
timing (``make maps-mujoco``, ``make maps``), so a plan uploaded by hand runs at the speed
it was planned at. The
plan is timed by the maps' own gait periods.
``maps/paper_gazebo.json`` is the paper's Gazebo regression. Prints a summary (length,
duration, gait switches, planning time per pass), or with ``--json`` one object
``{"summary": …, "plan": …}``.

The plan names only the robot's gaits: the robot description's ``gaits`` (the paper's
``tip`` and ``rectilinear`` unless it says), or Rectilinear and the turning gaits named by
``--turning-gait NAME`` (repeatable; each needs its map in ``--maps``, as
``maps/mujoco.json`` holds for every turning gait). Where a turn must fit a space, it is
made by the fastest of the turning gaits whose swept circle fits (docs/turning.md).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from gaits.names import Gait
from sim.world import DEFAULT_WORLD, ROBOT_WORLDS
from snakectl.commands._sim_common import world_arg
from snakectl.config import WORLD_MAP_FILES


def _floats(text: str, n: int, what: str) -> tuple[float, ...]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        vals = ()
    if len(vals) != n:
        raise argparse.ArgumentTypeError(f"{what} must be {n} comma-separated numbers, "
                                         f"got {text!r}")
    return vals


def add_gait_options(p: argparse.ArgumentParser) -> None:
    """``--turning-gait NAME``: the turning gaits the planner may use (``snakectl plan``,
    ``snakectl scenario``)."""
    from gaits.names import TURNING_GAITS

    p.add_argument("--turning-gait", action="append", default=[], metavar="NAME",
                   choices=[str(g) for g in TURNING_GAITS],
                   help="plan with Rectilinear and this turning gait (repeatable: the "
                   "planner picks, per turn, the fastest whose swept circle fits; one of "
                   + ", ".join(TURNING_GAITS) + "); default: the robot description's gaits")


def robot_gaits(args: argparse.Namespace, robot: Any) -> tuple[Gait, ...]:
    """The gaits the plan may name: ``--turning-gait`` with Rectilinear, else the robot's."""
    names = getattr(args, "turning_gait", None) or []
    if names:
        return (Gait.RECTILINEAR, *dict.fromkeys(Gait(n) for n in names))
    return tuple(robot.gaits)


def register(sub: Any) -> None:
    p = sub.add_parser("plan", help="plan a multi-gait route (seed, unicycle MPC, refinement)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--scenario", metavar="NAME", help="scenario name in scenarios/ (or a "
                       "path to a .scenario.yaml)")
    where.add_argument("--map", metavar="FILE.yaml", help="ROS map_server map YAML")
    p.add_argument("--start", metavar="X,Y,THETA_DEG",
                   type=lambda s: _floats(s, 3, "--start"), help="start pose, mm and deg")
    p.add_argument("--goal", metavar="X,Y", type=lambda s: _floats(s, 2, "--goal"),
                   help="goal position, mm")
    p.add_argument("--maps", metavar="FILE", help="control-to-action maps (JSON set or "
                   "directory); default: the maps of the world the robot runs in (--world), "
                   "maps/mujoco.json for mujoco, maps/articulated.json for articulated "
                   "(maps/paper_gazebo.json: the paper's)")
    p.add_argument("--world", type=world_arg("--world", ROBOT_WORLDS), default=DEFAULT_WORLD,
                   metavar="{" + ",".join(w.value for w in ROBOT_WORLDS) + "}",
                   help="the world the plan is for, which picks the default --maps: mujoco "
                   "(the rigid-body world the simulated robot runs in by default) or "
                   "articulated (the shape-centric model of the 13-link chain; 'shape', its "
                   "old name, is still taken)")
    add_gait_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--out", metavar="PLAN.json", help="write the plan (snakectl.plan/1)")
    p.add_argument("--plot", metavar="PLAN.png", help="draw map, seed, MPC and plan")
    p.set_defaults(run=run)


def summary(result: Any) -> dict[str, Any]:

    plan = result.plan
    tip_spots = sum(1 for a, b in zip(plan.waypoints[1:], plan.waypoints[2:], strict=False)
                    if a.gait != Gait.TIP and b.gait == Gait.TIP)
    tip_spots += 1 if len(plan.waypoints) > 1 and plan.waypoints[1].gait == Gait.TIP else 0
    return {
        "map": plan.map,
        "waypoints": len(plan.waypoints),
        "length_mm": round(plan.length_mm, 1),
        "duration_s": round(plan.duration_s, 2),
        "gait_switches": plan.gait_switches,
        "tip_spots": tip_spots,
        "turn_gaits": sorted({str(w.gait) for w in plan.waypoints[1:]
                              if w.gait != Gait.RECTILINEAR}),
        "method": result.method,
        "sharp_runs": len(result.sharp_runs),
        "planning_time_s": round(result.pass_times_s["total_s"], 3),
        "pass_times_s": {k: round(v, 3) for k, v in result.pass_times_s.items()
                         if k != "total_s"},
    }


def run(args: argparse.Namespace) -> int:
    import time
    from datetime import UTC, datetime

    from planner.errors import OccupancyMapError
    from planner.pipeline import PlannerConfig, plan_route
    from planner.plan import encode_plan
    from snakectl.config import load_robot
    from snakectl.mapfiles import load_gait_maps, load_occupancy_map, load_scenario

    robot = load_robot(args.robot)
    maps = load_gait_maps(args.maps or WORLD_MAP_FILES[getattr(args, "world", DEFAULT_WORLD)])
    if args.scenario:
        sc, grid = load_scenario(args.scenario)
        start, goal = args.start or sc.start, args.goal or sc.goal
    else:
        if args.start is None or args.goal is None:
            raise OccupancyMapError("--start/--goal", None, "are required with --map")
        grid = load_occupancy_map(args.map)
        start, goal = args.start, args.goal
    created = datetime.now(UTC).isoformat(timespec="seconds")
    config = PlannerConfig(gaits=robot_gaits(args, robot))
    result = plan_route(grid, robot, maps, start, goal, created,  # tuples: theirs or _floats
                        config, clock=time.perf_counter)
    summ = summary(result)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(encode_plan(result.plan, indent=1) + "\n")
    if args.plot:
        from snakectl.plan_plot import draw_plan

        draw_plan(grid, result, start, goal, args.plot)
    if args.json:
        json.dump({"summary": summ, "plan": result.plan.to_mapping()}, sys.stdout)
        sys.stdout.write("\n")
    else:
        print(f"plan on {summ['map']}: {summ['waypoints']} waypoints, "
              f"{summ['length_mm'] / 1000:.2f} m, {summ['duration_s']:.0f} s, "
              f"{summ['gait_switches']} gait switches, {summ['tip_spots']} turn-in-place "
              f"spots ({summ['method']}); planned in {summ['planning_time_s']:.2f} s "
              f"(seed {summ['pass_times_s']['seed_s']:.2f}, MPC "
              f"{summ['pass_times_s']['mpc_s']:.2f}, refine "
              f"{summ['pass_times_s']['refine_s']:.2f})")
        if args.out:
            print(f"plan written to {args.out}")
    return 0
