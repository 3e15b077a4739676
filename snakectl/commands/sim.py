"""``snakectl sim tip|rectilinear|omega|cmu-turn|conical-sidewinding|frequency-turning``:
simulate a gait on a body model (the turning gaits of :mod:`gaits.turning`, given by their
joint angles, on the chain only: ``--model articulated`` or ``mujoco``).

``--model`` chooses the body: the shape-centric dynamics with the gait's continuous curve
(the default) or the articulated 13-link chain, or the rigid-body MuJoCo world
(``mujoco``, with ``--world-file``, ``--world-profile`` — ``varied``: friction patches and
geared servos — and its Coulomb friction options).

Output contract (``--json``): one JSON object

    {"gait": ..., "<parameter with unit>": ..., "model": "continuous" | "articulated" | "mujoco",
     "cycles": n, "dx_mm": ..., "dy_mm": ..., "dtheta_deg": ..., "duration_s": ...,
     "xi_mean": [mm/s, mm/s, deg/s], "model_parameters": {...}}

``dx_mm, dy_mm, dtheta_deg`` are the net motion of the body frame in the world, which starts
at the origin facing +x; ``xi_mean`` is the body velocity averaged over the whole run.
With ``--fan`` (Turn-in-Place; the paper's Figure 3) the runs are Ā = −120 … 120 mm by 20
and the output is ``{"fan": [<one object as above per Ā>]}``.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from gaits.names import Gait
from snakectl.commands._sim_common import add_model_options


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "sim",
        help="simulate a gait in a world (continuous, articulated, mujoco), or the robot",
        description="Run whole gait cycles of a gait in a world (--model: the gait's "
        "continuous curve or the articulated 13-link chain on the shape-centric dynamics, "
        "or the rigid-body MuJoCo world) from the origin facing +x and print the net motion "
        "and the mean body velocity; or run the simulated robot on a bus (sim robot).",
    )
    gaits = p.add_subparsers(dest="gait", metavar="GAIT", required=True)
    tip = gaits.add_parser(Gait.TIP, help="Turn-in-Place",
                           description="Turn-in-Place: peak amplitude Ā in mm, |Ā| ≤ 120.")
    tip.add_argument("--amplitude", type=float, metavar="MM",
                     help="peak amplitude Ā in mm, within [-120, 120] (not with --fan)")
    tip.add_argument("--fan", action="store_true",
                     help="the paper's Figure 3: Ā from -120 to 120 mm by 20")
    rl = gaits.add_parser(Gait.RECTILINEAR, help="Rectilinear",
                          description="Rectilinear: reference curvature κ in 1/mm.")
    rl.add_argument("--curvature", type=float, required=True, metavar="PER_MM",
                    help="reference curvature κ in 1/mm, within [-1.5e-3, 1.5e-3]")
    from snakectl.commands import sim_robot

    sim_robot.add_parser(gaits)
    from snakectl.commands.gait import add_turning_parsers

    for g in (tip, rl, *add_turning_parsers(gaits)):
        g.add_argument("--cycles", type=int, default=10, metavar="N",
                       help="gait cycles to run (default 10)")
        add_model_options(g)
        g.add_argument("--json", action="store_true", help="print one JSON object")
        g.add_argument("--plot", metavar="FILE.png",
                       help="draw the trajectory (with --fan: the Figure 3 fan)")
        g.set_defaults(run=run)


def _one(gait: str, value: float, robot: Any, model: str, cycles: int, cfg: Any) -> Any:
    from sim.runs import run_gait

    return run_gait(gait, value, robot, model, cycles, cfg)


def _summary(r: Any, parameter: str, params: dict[str, Any]) -> dict[str, Any]:
    dx, dy, dth = r.net
    return {
        "gait": r.gait,
        parameter: r.param,
        "model": r.body_model,
        "cycles": r.cycles,
        "dx_mm": round(float(dx), 6),
        "dy_mm": round(float(dy), 6),
        "dtheta_deg": round(float(dth), 6),
        "duration_s": round(r.duration_s, 9),
        "xi_mean": [round(float(v), 6) for v in r.xi_mean],
        "model_parameters": params,
    }


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from gaits.errors import check_range
    from gaits.registry import get_gait
    from sim.errors import SimulationError
    from sim.runs import model_parameters
    from snakectl.commands._sim_common import open_runner, print_progress, run_config
    from snakectl.config import load_robot

    robot = load_robot(args.robot)
    spec = get_gait(args.gait)
    cycles = int(check_range("--cycles", args.cycles, 1, 10_000, "cycles"))
    cfg = run_config(args, spec.name)
    params = model_parameters(spec.name, robot, args.model, cfg, cycles, 0)
    fan = spec.name is Gait.TIP and args.fan
    if spec.name is Gait.TIP:
        if fan and args.amplitude is not None:
            raise SimulationError("--fan runs its own amplitudes; leave out --amplitude")
        if not fan and args.amplitude is None:
            raise SimulationError("give --amplitude MM (or --fan)")
    values = list(np.linspace(-120.0, 120.0, 13)) if fan else [
        args.curvature if spec.name is Gait.RECTILINEAR else args.amplitude]
    calls = [(spec.name, float(v), robot, args.model, cycles, cfg) for v in values]
    if fan:
        with open_runner(args) as runner:
            results = runner.map(_one, calls, print_progress(
                lambda i, r: f"{spec.parameter} = {r.param:g}: dθ = {r.net[2]:.2f}°"))
    else:
        results = [_one(*calls[0])]
    summaries = [_summary(r, spec.parameter, params) for r in results]
    if args.plot:
        from snakectl.plots.sim import plot_fan, plot_trajectory

        if fan:
            plot_fan(results, args.plot, f"Turn-in-Place, {cycles} cycles, {args.model} model")
        else:
            plot_trajectory(results[0], args.plot)
    if args.json:
        json.dump({"fan": summaries} if fan else summaries[0], sys.stdout)
        sys.stdout.write("\n")
    else:
        for s in summaries:
            print(f"{s['gait']} {spec.parameter} = {s[spec.parameter]:g} {spec.unit} "
                  f"({s['model']}, {s['cycles']} cycles, {s['duration_s']:g} s): "
                  f"dx {s['dx_mm']:.1f} mm, dy {s['dy_mm']:.1f} mm, dθ {s['dtheta_deg']:.2f}°; "
                  f"mean ξ = ({s['xi_mean'][0]:.3f} mm/s, {s['xi_mean'][1]:.3f} mm/s, "
                  f"{s['xi_mean'][2]:.4f} deg/s)")
        if args.plot:
            print(f"picture: {args.plot}")
    return 0
