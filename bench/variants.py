"""Gait variants measured in the rigid-body world (MuJoCo): the candidates' table of
docs/dynamics.md, as JSON.

Each Turn-in-Place candidate is a chain variant's shape — amplitude profile, contact-length
rounding, lift height (clearance) and ramp width, ground margin past each contact segment —
timed by the robot's joint limits (:mod:`gaits.timing`, the candidate's own peaks over
|Ā| ≤ 120 mm, never faster than the paper's 5 s), driven through the joint smoother's steady
command (what the drives are sent) into the MuJoCo world at Ā = +120 and −120 mm. Reported:
the period and what set it, the joints' peaks against the limits, the turn rate ω and the
drift (x, y) at both signs, their mirror mismatch, and the smoothed command's peaks (finite
differences at the control rate) against the limits.

Rectilinear candidates: the hump's height, its share of the wavelength and the wavelength,
each timed by the limits likewise (never faster than 0.4 Hz), at κ = 0, reporting the crawl
speed; and the paper's shape at other frequencies (what the timing alone does).

    .venv/bin/python bench/variants.py [--gait tip|rectilinear|both] [--cycles 5] [--quick]

Prints one JSON object ``{"tip": [...], "rectilinear": [...]}`` (progress on stderr).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Any

# bench/ holds a sim.py: keep this folder off the path, or it hides the `sim` package
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

import numpy as np  # noqa: E402

from firmware_host.smoother import periodic_response  # noqa: E402
from gaits import rectilinear, tip  # noqa: E402
from gaits.registry import get_gait  # noqa: E402
from gaits.table import fit_cycle  # noqa: E402
from gaits.timing import LIMIT_FRACTION, derive_timing  # noqa: E402
from snakectl.config import load_robot  # noqa: E402

#: Turn-in-Place candidates: name → TipParams fields over the paper's (ground margin in links)
TIP_CANDIDATES: dict[str, dict[str, Any]] = {
    "paper shape, 1 link margin": {"margin_links": 1.0},
    "robot variant (sin², ±80, 120 ramps, 25 mm), 1 link": {**tip.CHAIN_VARIANT,
                                                              "margin_links": 1.0},
    "robot variant, ½ link": {**tip.CHAIN_VARIANT, "margin_links": 0.5},
    "robot variant, no margin": {**tip.CHAIN_VARIANT, "margin_links": 0.0},
    "sin², ±40, 80 ramps, 25 mm, ½ link": {"amplitude_profile": "raised_cosine",
                                          "contact_blend_mm": 40.0, "ramp_mm": 80.0,
                                          "clearance_mm": 25.0, "margin_links": 0.5},
    "sin², ±40, 80 ramps, 25 mm, no margin": {"amplitude_profile": "raised_cosine",
                                             "contact_blend_mm": 40.0, "ramp_mm": 80.0,
                                             "clearance_mm": 25.0, "margin_links": 0.0},
    "sin², ±80, 120 ramps, 35 mm, ½ link": {**tip.CHAIN_VARIANT, "clearance_mm": 35.0,
                                           "margin_links": 0.5},
    "sine, ±80, 120 ramps, 25 mm, ½ link": {**tip.CHAIN_VARIANT, "amplitude_profile": "sine",
                                           "margin_links": 0.5},
}


def tip_shape(fields: dict[str, Any]):
    f = dict(fields)
    links = f.pop("margin_links")

    def shape(value: float, robot):
        p = tip.TipParams(value, body_length_mm=robot.body_length_mm)
        return dataclasses.replace(p, ground_margin_mm=links * robot.link_length_mm, **f)
    return shape


def command_peaks(robot, q_cmd: np.ndarray, dt: float) -> list[float]:
    """Largest |v|, |a|, |j| of a periodic command sampled every ``dt`` (finite differences)."""
    q = np.vstack([q_cmd, q_cmd[:3]])
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    return [float(np.abs(x).max()) for x in (v, a, j)]


def run_world(robot, world, params, spec, cycles: int, warmup: int) -> dict[str, Any]:
    from sim.mujoco_runs import simulate_joints
    from sim.sources import sampled_joints

    period = float(params.period_s)
    q, _ = fit_cycle(spec, params, robot, 100)
    t = period * np.arange(100) / 100
    dt = 1.0 / robot.control_rate_hz
    r = periodic_response(robot, t, q, period, dt)
    traj = simulate_joints(robot, world, sampled_joints(r.t_s, r.q_rad, period),
                           cycles * period, period / 200)
    xi = traj.mean_xi(warmup * period)
    return {"xi": [float(xi[0]), float(xi[1]), math.degrees(float(xi[2]))],
            "command_peaks": command_peaks(robot, r.q_rad, dt), "lag_rad": r.lag_rad}


def tip_rows(robot, world, cycles: int, names: list[str]) -> list[dict[str, Any]]:
    spec = get_gait("tip")
    rows = []
    for name in names:
        shape = tip_shape(TIP_CANDIDATES[name])
        print(f"tip: {name}", file=sys.stderr)
        tm = derive_timing(spec, shape, robot, tip.PAPER_PERIOD_S)
        row: dict[str, Any] = {"candidate": name, "fields": TIP_CANDIDATES[name],
                               "timing": tm.as_dict()}
        for a in (120.0, -120.0):
            p = tip.with_period(shape(a, robot), tm.period_s)
            w = run_world(robot, world, p, spec, cycles, 1)
            row[f"A_{a:+.0f}"] = {"omega_deg_s": w["xi"][2], "x_mm_s": w["xi"][0],
                                  "y_mm_s": w["xi"][1], "command_peaks": w["command_peaks"],
                                  "lag_rad": w["lag_rad"]}
        wp, wn = row["A_+120"]["omega_deg_s"], row["A_-120"]["omega_deg_s"]
        row["omega_120_deg_s"] = wp
        row["mirror_mismatch"] = abs(wp + wn) / max(abs(wp), abs(wn), 1e-12)
        row["drift_120_mm_s"] = math.hypot(row["A_+120"]["x_mm_s"], row["A_+120"]["y_mm_s"])
        rows.append(row)
    return rows


#: Rectilinear candidates: name → RectilinearParams fields over the paper's shape
RL_CANDIDATES: dict[str, dict[str, Any]] = {
    "paper shape (60 mm over 2/3 of 390 mm)": {},
    "60 mm over 0.8 of 390 mm": {"lift_fraction": 0.8},
    "60 mm over 0.8 of 330 mm": {"lift_fraction": 0.8, "wavelength_mm": 330.0},
    "60 mm over 2/3 of 450 mm": {"wavelength_mm": 450.0},
    "80 mm over the whole 500 mm": {"amplitude_mm": 80.0, "lift_fraction": 1.0,
                                    "wavelength_mm": 500.0},
}


def rl_shape(fields: dict[str, Any]):
    def shape(value: float, robot):
        return dataclasses.replace(rectilinear.RectilinearParams(
            value, body_length_mm=robot.body_length_mm), **fields)
    return shape


def rl_rows(robot, world, cycles: int, names: list[str] | None = None
            ) -> list[dict[str, Any]]:
    spec = get_gait("rectilinear")
    rows = []
    paper = 1.0 / abs(rectilinear.PAPER_FREQUENCY_HZ)
    for name in names or list(RL_CANDIDATES):
        shape = rl_shape(RL_CANDIDATES[name])
        tm = derive_timing(spec, shape, robot, paper)
        print(f"rectilinear: {name} at {tm.period_s:.2f} s", file=sys.stderr)
        p = rectilinear.with_period(shape(0.0, robot), tm.period_s)
        w = run_world(robot, world, p, spec, cycles, 1)
        rows.append({"candidate": name, "fields": RL_CANDIDATES[name], "timing": tm.as_dict(),
                     "speed_mm_s": w["xi"][0], "omega_deg_s": w["xi"][2],
                     "command_peaks": w["command_peaks"], "lag_rad": w["lag_rad"]})
    return rows


def rl_timing_rows(robot, world, cycles: int) -> list[dict[str, Any]]:
    """The paper's shape at other frequencies (what the timing alone does)."""
    spec = get_gait("rectilinear")
    tm = derive_timing(spec, spec.make_shape, robot, 1.0 / abs(rectilinear.PAPER_FREQUENCY_HZ))
    rows = []
    for label, period in (("paper 0.4 Hz", 2.5), ("limits (timing)", tm.period_s),
                          ("0.3 Hz", 1 / 0.3), ("0.25 Hz (the first limits')", 4.0)):
        print(f"rectilinear: {label}", file=sys.stderr)
        p = rectilinear.with_period(spec.make_shape(0.0, robot), period)
        w = run_world(robot, world, p, spec, cycles, 1)
        within = [w["command_peaks"][k] <= lim * (1 + 1e-6) + (robot.jerk_limits_rad_s3.min()
                                                               / robot.control_rate_hz
                                                               if k == 1 else 0.0)
                  for k, lim in enumerate((robot.velocity_limits_rad_s.min(),
                                           robot.acceleration_limits_rad_s2.min(),
                                           2 * robot.jerk_limits_rad_s3.min()))]
        rows.append({"candidate": label, "period_s": period,
                     "gait_within_fraction": period >= tm.period_s - 1e-9,
                     "speed_mm_s": w["xi"][0], "omega_deg_s": w["xi"][2],
                     "command_peaks": w["command_peaks"], "command_within_limits": all(within),
                     "lag_rad": w["lag_rad"]})
    return rows


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--gait", choices=("tip", "rectilinear", "both"), default="both")
    ap.add_argument("--cycles", type=int, default=5)
    ap.add_argument("--only", action="append", metavar="NAME",
                    help="Turn-in-Place candidate(s) by name (default: all)")
    ap.add_argument("--only-rl", action="append", metavar="NAME",
                    help="Rectilinear candidate(s) by name (default: all)")
    args = ap.parse_args()
    from sim.mujoco_world import WorldConfig

    robot = load_robot()
    world = WorldConfig()
    out: dict[str, Any] = {"robot_limits": {
        "velocity_rad_s": float(robot.velocity_limits_rad_s.min()),
        "acceleration_rad_s2": float(robot.acceleration_limits_rad_s2.min()),
        "jerk_rad_s3": float(robot.jerk_limits_rad_s3.min()),
        "gait_fraction": LIMIT_FRACTION}, "cycles": args.cycles}
    if args.gait in ("tip", "both"):
        out["tip"] = tip_rows(robot, world, args.cycles, args.only or list(TIP_CANDIDATES))
    if args.gait in ("rectilinear", "both"):
        out["rectilinear"] = rl_rows(robot, world, args.cycles, args.only_rl)
        out["rectilinear_timing"] = rl_timing_rows(robot, world, args.cycles)
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
