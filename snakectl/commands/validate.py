"""``snakectl validate``: the paper's validation table, regenerated.

Runs Turn-in-Place at Ā = ±40, ±80, ±120 mm and Rectilinear at κ = 0, ±7.5e−4, ±1.5e−3 1/mm
on each body model — ``continuous`` (the gait curve, shape-centric), ``articulated`` (the
13-link chain, shape-centric) and ``mujoco`` (the same joints, rigid bodies with Coulomb
contact) — for ``--cycles`` cycles (default 10), averaging after ``--warmup`` (default 2),
and prints them next to the paper's model, Gazebo and robot points: ω and the drift for
Turn-in-Place, speed and turn rate for Rectilinear. The chain models are driven by the
joint smoother's steady command (what the drives are asked to reach).

``--json`` prints one object: ``{"tip": {"rows": [...], "omega_slope_deg_s_per_mm": {...}},
"rectilinear": {"rows": [...], "omega_slope_deg_mm_per_s": {...}}, "settings": {...}}``;
each row has ``source``, ``param`` (Ā in mm or κ in 1/mm), ``xi_x_mm_s``, ``xi_y_mm_s``,
``drift_mm_s``, ``omega_deg_s``. ``--plot FILE.png`` draws the figure (the paper's Figure 4
layout: ξ̄_x, ξ̄_y, ω̄ over Ā, and the Rectilinear row over κ).
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from gaits.names import Gait
from sim.world import RENAMED, World
from snakectl.commands._sim_common import add_execution_options

MODELS = tuple(w.value for w in World)


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    from snakectl.commands._sim_common import add_world_file_options

    p = sub.add_parser("validate", help="the paper's validation table: every body model next "
                       "to the paper's points", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--models", default=",".join(MODELS), metavar="LIST",
                   help=f"comma-separated body models (default {','.join(MODELS)})")
    p.add_argument("--cycles", type=int, default=10, metavar="N",
                   help="gait cycles per run (default 10)")
    p.add_argument("--warmup", type=int, default=2, metavar="N",
                   help="cycles left out of the average (default 2)")
    add_world_file_options(p, "the MuJoCo world (default config/world_mujoco.toml)")
    p.add_argument("--paper-points", metavar="FILE.csv",
                   help="the paper's Figure 4 points (default: the copy shipped with "
                   "snakectl)")
    add_execution_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE.png", help="draw the validation figure")
    p.set_defaults(run=run)


def _table(rows: list[dict[str, Any]], params: list[float], key: str, fmt: str,
           head: str) -> list[str]:
    sources = list(dict.fromkeys(r["source"] for r in rows))
    width = max(len(s) for s in sources) + 2
    out = [f"{head:<{width}}" + "".join(f"{p:>10g}" for p in params)]
    for s in sources:
        cells = []
        for p in params:
            v = [r[key] for r in rows if r["source"] == s and abs(r["param"] - p) < 1e-12]
            cells.append(f"{v[0]:>10{fmt}}" if v else f"{'':>10}")
        out.append(f"{s:<{width}}" + "".join(cells))
    return out


def run(args: argparse.Namespace) -> int:
    from firmware_host.smoother import smoother
    from gaits.errors import check_range
    from sim.errors import SimulationError
    from sim.validation import (
        RL_CURVATURES_PER_MM,
        TIP_AMPLITUDES_MM,
        model_config,
        omega_slope,
        rectilinear_rows,
        tip_rows,
    )
    from snakectl.commands._sim_common import load_world_of, open_runner, read_paper_points
    from snakectl.commands.sweep import sweep
    from snakectl.config import load_robot

    robot = load_robot(args.robot)
    from snakectl.commands._sim_common import world_arg

    names = [m.strip() for m in args.models.split(",") if m.strip()]
    bad = [m for m in names if m not in MODELS and m not in RENAMED]
    if bad or not names:
        raise SimulationError(f"--models {args.models!r}: unknown {bad}; known: "
                              f"{', '.join(MODELS)}")
    models = [world_arg("--models")(m) for m in names]
    cycles = int(check_range("--cycles", args.cycles, 2, 10_000, "cycles"))
    warmup = int(check_range("--warmup", args.warmup, 0, cycles - 1, "cycles"))
    world = load_world_of(args) if "mujoco" in models else None
    tip_pts: dict[str, Any] = {}
    rl_pts: dict[str, Any] = {}
    with open_runner(args) as runner:  # one pool or cluster for every sweep
        for m in models:
            cfg = model_config(m, world, smoother)
            print(f"validate: {m}, Turn-in-Place and Rectilinear, {cycles} cycles, on "
                  f"{runner.engine.value}", file=sys.stderr)
            tip_pts[m] = sweep(Gait.TIP, list(TIP_AMPLITUDES_MM), robot, m, cycles, warmup,
                               cfg, runner)
            rl_pts[m] = sweep(Gait.RECTILINEAR, list(RL_CURVATURES_PER_MM), robot, m,
                              cycles, warmup, cfg, runner)
    paper = read_paper_points(args.paper_points)
    tip = tip_rows(tip_pts, paper)
    rl = rectilinear_rows(rl_pts)
    doc = {
        str(Gait.TIP): {"rows": tip, "omega_slope_deg_s_per_mm": {
            s: omega_slope(tip, s) for s in dict.fromkeys(r["source"] for r in tip)}},
        str(Gait.RECTILINEAR): {"rows": rl, "omega_slope_deg_mm_per_s": {
            s: omega_slope(rl, s) for s in dict.fromkeys(r["source"] for r in rl)}},
        "settings": {"models": models, "cycles": cycles, "warmup_cycles": warmup,
                     "servo": "smoother", "world": world.as_mapping() if world else None,
                     "world_profile": args.world_profile,
                     "paper_points": bool(paper)},
    }
    if args.plot:
        from snakectl.plots.validation import plot_validation

        plot_validation(tip, rl, args.plot)
    if args.json:
        json.dump(doc, sys.stdout)
        sys.stdout.write("\n")
        return 0
    amps = list(TIP_AMPLITUDES_MM)
    print("Turn-in-Place: ω (deg/s)")
    print("\n".join(_table(tip, amps, "omega_deg_s", ".2f", "Ā (mm)")))
    print("\nTurn-in-Place: drift |ξ̄_x, ξ̄_y| (mm/s)")
    print("\n".join(_table(tip, amps, "drift_mm_s", ".2f", "Ā (mm)")))
    ks = list(RL_CURVATURES_PER_MM)
    print("\nRectilinear: speed ξ̄_x (mm/s)")
    print("\n".join(_table(rl, ks, "xi_x_mm_s", ".1f", "κ (1/mm)")))
    print("\nRectilinear: turn rate ω (deg/s)")
    print("\n".join(_table(rl, ks, "omega_deg_s", ".2f", "κ (1/mm)")))
    if args.plot:
        print(f"\npicture: {args.plot}")
    return 0
