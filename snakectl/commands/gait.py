"""``snakectl gait tip|rectilinear``: sample a gait, fit it to the joints, print or draw it.

Output contract (``--json``): one JSON object

    {"gait": ..., "<parameter with unit>": ..., "period_s": ..., "rate_hz": ...,
     "cycles": ..., "robot": ...,
     "samples": [{"t_s": ..., "joints_rad": [12], "link_contact": [13 × bool],
                  "fit_error_mm": ...}, ...],
     "summary": {"samples": n, "fit_error_max_mm": ..., "fit_error_mean_mm": ...,
                 "planar_error_max_mm": ..., "joint_abs_max_rad": ...,
                 "joint_limit_rad": ..., "saturated_samples": ...}}

``link_contact[i]`` is true when link i (0 = tail) rests on the ground in the fitted chain.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "gait",
        help="sample a gait, fit it to the 12 joints, print joints/contacts/fit error",
        description="Sample a gait over whole cycles at a fixed rate, fit each instant to the "
        "robot's 12 joints and print, per sample, the time, the joint angles, the links on "
        "the ground and the fit error.",
    )
    gaits = p.add_subparsers(dest="gait", metavar="GAIT", required=True)
    tip = gaits.add_parser("tip", help="Turn-in-Place (standing wave, contact schedule)",
                           description="Turn-in-Place: peak amplitude Ā in mm, |Ā| ≤ 120.")
    tip.add_argument("--amplitude", type=float, required=True, metavar="MM",
                     help="peak amplitude Ā in mm, within [-120, 120]; its sign sets the "
                     "turning direction")
    rl = gaits.add_parser("rectilinear", help="Rectilinear (travelling lift wave along an arc)",
                          description="Rectilinear: reference curvature κ in 1/mm, "
                          "|κ| ≤ 1.5e-3.")
    rl.add_argument("--curvature", type=float, required=True, metavar="PER_MM",
                    help="reference curvature κ in 1/mm, within [-1.5e-3, 1.5e-3]")
    for g in (tip, rl):
        g.add_argument("--cycles", type=int, default=1, metavar="N",
                       help="number of gait cycles to sample (default 1)")
        g.add_argument("--rate", type=float, default=None, metavar="HZ",
                       help="samples per second (default: the robot's control rate)")
        g.add_argument("--json", action="store_true", help="print one JSON object")
        g.add_argument("--plot", metavar="FILE.png",
                       help="draw body curve, fitted chain and contact at several instants")
        g.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from gaits.errors import check_range
    from gaits.fit import fit_curve, fit_sigma_mm
    from gaits.registry import get_gait
    from snakectl.config import load_robot

    robot = load_robot(args.robot)
    spec = get_gait(args.gait)
    value = args.amplitude if spec.name == "tip" else args.curvature
    params = spec.make_params(value, robot, True)
    cycles = int(check_range("--cycles", args.cycles, 1, 1000, "cycles"))
    rate = check_range("--rate", args.rate if args.rate is not None else robot.control_rate_hz,
                       0.1, 1000.0, "Hz")
    period = float(params.period_s)
    n = math.floor(cycles * period * rate + 1e-9) + 1
    sigma = fit_sigma_mm(robot)

    samples: list[dict[str, Any]] = []
    fits = []
    previous = None
    for i in range(n):
        t = i / rate
        fit = fit_curve(spec.body_curve(t, params, sigma), robot, previous)
        previous = fit
        fits.append(fit)
        samples.append({
            "t_s": round(t, 9),
            "joints_rad": [round(float(q), 9) for q in fit.q_rad],
            "link_contact": [bool(c) for c in fit.link_contact],
            "fit_error_mm": round(fit.fit_error_mm, 6),
        })
        if not args.json and sys.stderr.isatty() and n > 200 and i % 50 == 0:
            print(f"\r  fitting {i + 1}/{n}", end="", file=sys.stderr)
    if not args.json and sys.stderr.isatty() and n > 200:
        print("\r" + " " * 30 + "\r", end="", file=sys.stderr)

    errs = np.array([f.fit_error_mm for f in fits])
    qmax = float(max(np.abs(f.q_rad).max() for f in fits))
    summary = {
        "samples": n,
        "fit_error_max_mm": round(float(errs.max()), 6),
        "fit_error_mean_mm": round(float(errs.mean()), 6),
        "planar_error_max_mm": round(max(f.planar_error_mm for f in fits), 6),
        "joint_abs_max_rad": round(qmax, 9),
        "joint_limit_rad": round(float(robot.position_limits_rad.min()), 9),
        "saturated_samples": int(sum(f.saturated for f in fits)),
    }
    out = {
        "gait": spec.name,
        spec.parameter: value,
        "period_s": period,
        "rate_hz": rate,
        "cycles": cycles,
        "robot": robot.name,
        "samples": samples,
        "summary": summary,
    }
    if args.plot:
        from snakectl.plots.gait import plot_gait

        plot_gait(spec, params, robot, args.plot)
    if args.json:
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
    else:
        _print_table(out, spec.parameter, spec.unit)
        if args.plot:
            print(f"picture: {args.plot}")
    return 0


def _print_table(out: dict[str, Any], parameter: str, unit: str) -> None:
    print(f"{out['gait']}  {parameter} = {out[parameter]:g} {unit}   period {out['period_s']:g} s"
          f"   {out['cycles']} cycle(s) at {out['rate_hz']:g} Hz   robot {out['robot']}")
    print("   t_s   links on the ground (tail→head)   fit_error_mm   max|q| deg")
    step = max(1, len(out["samples"]) // 25)
    for s in out["samples"][::step]:
        bar = "".join("#" if c else "." for c in s["link_contact"])
        qd = max(abs(q) for q in s["joints_rad"]) * 180 / math.pi
        print(f"{s['t_s']:7.2f}   {bar:^33}   {s['fit_error_mm']:11.2f}   {qd:9.1f}")
    sm = out["summary"]
    print(f"fit error: max {sm['fit_error_max_mm']:.2f} mm, mean {sm['fit_error_mean_mm']:.2f} mm "
          f"(planar max {sm['planar_error_max_mm']:.2f} mm); largest joint angle "
          f"{math.degrees(sm['joint_abs_max_rad']):.1f}° of ±"
          f"{math.degrees(sm['joint_limit_rad']):.0f}°; {sm['saturated_samples']} sample(s) "
          "clipped at a joint limit")
