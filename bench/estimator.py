"""Estimator benchmark: the cost of one 100 Hz cycle of :class:`planner.estimator.Estimator`.
Prints one JSON object (µs, median and p99 over ``--cycles`` cycles):

- ``predict_cycle``: one :meth:`Estimator.step` with odometry (its covariance from the drift
  figures) and a gyro rate — what every cycle costs; budget 50 µs median.
- ``predict_cycle_own_cov``: the same with the odometry's own 3×3 covariance (checked).
- ``predict_matrix_form``: :func:`planner.estimator.predict`, the same step as numpy 4×4
  matrices — the closed form's reason to exist.
- ``fix_on_time_cycle``: a step and a fix stamped at it.
- ``late_fix_cycle``: a step and a fix 0.2 s old: applied 20 cycles back and those 20 cycles
  propagated again; budget 0.5 ms. Every cycle brings such a fix (a dense late stream), so
  each of the 20 cycles also re-applies the fix it holds: the worst case.
- ``late_fix_cycle_sparse``: the same with a fix every 0.5 s (the cycles propagated again
  hold no fix), timed on the cycles that apply one (the ``est.mean`` read for the simulated
  camera excluded).
- ``onboard``: the daemon's whole estimate a cycle (:class:`planner.onboard.OnboardEstimator`:
  the joints of a Rectilinear crawl, the gyro's three axes, the maps' increment) — the
  cycles that only gather (``gather``), the one in five that closes the 50 ms window
  (``window``: the kinematic odometry's fit, the body's turn, the filter's step), and the
  mean over all (``mean_us``, what a cycle costs on average).

    python bench/estimator.py [--cycles N]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.estimator import Estimator, EstimatorConfig, Fix, Odometry, predict

DT = 0.01
BUDGET_CYCLE_US = 50.0
BUDGET_LATE_FIX_US = 500.0


def _stats(ns: list[int]) -> dict[str, float]:
    us = sorted(n / 1000.0 for n in ns)
    return {"median_us": round(statistics.median(us), 2),
            "p99_us": round(us[min(len(us) - 1, int(0.99 * len(us)))], 2)}


def _run(cycles: int, body: Callable[[int], object]) -> list[int]:
    ns = []
    for k in range(cycles):
        t0 = time.perf_counter_ns()
        body(k)
        ns.append(time.perf_counter_ns() - t0)
    return ns


def _onboard(cycles: int) -> dict[str, object]:
    from gaits.maps import linear_maps
    from gaits.names import Gait
    from gaits.table_store import table_for
    from planner.onboard import CycleInputs, OnboardEstimator
    from snakectl.config import load_robot

    robot = load_robot()
    table = table_for(Gait.RECTILINEAR, robot)
    est = OnboardEstimator(robot, linear_maps())
    qs = [robot.counts_to_rad(robot.rad_to_counts(table.joint_targets(0.0, k / 500.0)))
          for k in range(500)]  # one crawl cycle, as the encoders report it
    gyro = np.array([0.01, -0.02, 0.03])
    est.step(0.0, CycleInputs(qs[0], gyro))
    est.offer_fix((0.0, 0.0, 0.0), 0.01)
    gather: list[int] = []
    window: list[int] = []
    for k in range(1, cycles + 1):
        inputs = CycleInputs(qs[k % len(qs)], gyro, "rectilinear", 0.0)
        t0 = time.perf_counter_ns()
        est.step(k * DT, inputs)
        ns = time.perf_counter_ns() - t0
        (window if k % 5 == 0 else gather).append(ns)
    every = gather + window
    return {"gather": _stats(gather), "window": _stats(window),
            "mean_us": round(statistics.fmean(every) / 1000.0, 2)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=20000)
    args = ap.parse_args()
    cfg = EstimatorConfig()
    rng = np.random.default_rng(0)
    gyro = (0.01 + 1e-3 * rng.standard_normal(args.cycles + 200)).tolist()
    odos = [Odometry(0.36, 0.01 * math.sin(k / 9), 0.001) for k in range(args.cycles + 200)]
    r = np.diag([25.0, 25.0, 1e-4])
    out: dict[str, object] = {"cycles": args.cycles, "rate_hz": 1.0 / DT}

    est = Estimator(cfg, [0, 0, 0, 0], None, 0.0)
    out["predict_cycle"] = _stats(_run(args.cycles, lambda k: est.step(
        (k + 1) * DT, odos[k], gyro[k])))

    own = np.diag([0.01, 0.01, 1e-8])
    odos_own = [Odometry(o.dx_mm, o.dy_mm, o.dtheta_rad, own) for o in odos]
    est = Estimator(cfg, [0, 0, 0, 0], None, 0.0)
    out["predict_cycle_own_cov"] = _stats(_run(args.cycles, lambda k: est.step(
        (k + 1) * DT, odos_own[k], gyro[k])))

    state = [np.zeros(4), np.diag([1.0, 1.0, 1e-6, 3e-4])]

    def matrix_step(k: int) -> None:
        state[0], state[1] = predict(state[0], state[1], odos[k], gyro[k], DT, cfg)

    out["predict_matrix_form"] = _stats(_run(args.cycles, matrix_step))

    est = Estimator(cfg, [0, 0, 0, 0], None, 0.0)

    def on_time(k: int) -> None:
        est.step((k + 1) * DT, odos[k], gyro[k])
        x, y, th, _ = est.mean
        est.fix(Fix(x, y, th, r, (k + 1) * DT))

    out["fix_on_time_cycle"] = _stats(_run(args.cycles // 10, on_time))

    est = Estimator(cfg, [0, 0, 0, 0], None, 0.0)
    poses: list[tuple[float, float, float]] = []
    lag = round(0.2 / DT)

    def late(k: int) -> None:
        est.step((k + 1) * DT, odos[k], gyro[k])
        poses.append(tuple(est.mean[:3]))  # the pose a perfect camera would report, late
        if k >= lag:
            est.fix(Fix(*poses[k - lag], r, (k + 1 - lag) * DT))

    ns = _run(args.cycles // 10 + lag, late)[lag:]
    out["late_fix_cycle"] = {**_stats(ns), "fix_age_s": lag * DT,
                             "repropagated": est.last_fix.repropagated if est.last_fix else None,
                             "accepted": est.accepted_fixes}
    est = Estimator(cfg, [0, 0, 0, 0], None, 0.0)
    poses.clear()
    every = 50  # sparse: a fix every 0.5 s, so no fix among the 20 cycles propagated again
    sparse_ns: list[int] = []

    def sparse(k: int) -> None:
        t0 = time.perf_counter_ns()
        est.step((k + 1) * DT, odos[k], gyro[k])
        t1 = time.perf_counter_ns()
        poses.append(tuple(est.mean[:3]))
        if k >= lag and (k - lag) % every == 0:
            fix = Fix(*poses[k - lag], r, (k + 1 - lag) * DT)
            t2 = time.perf_counter_ns()
            est.fix(fix)
            sparse_ns.append(time.perf_counter_ns() - t2 + (t1 - t0))

    _run(args.cycles, sparse)
    out["late_fix_cycle_sparse"] = {**_stats(sparse_ns), "fix_every_s": every * DT,
                                    "fixes": len(sparse_ns)}
    out["onboard"] = _onboard(args.cycles)
    out["budget"] = {"cycle_median_us": BUDGET_CYCLE_US, "late_fix_cycle_us": BUDGET_LATE_FIX_US}
    out["within_budget"] = bool(
        out["predict_cycle"]["median_us"] <= BUDGET_CYCLE_US  # type: ignore[index]  # out holds objects: this one is a _stats dict
        and out["late_fix_cycle"]["median_us"] <= BUDGET_LATE_FIX_US)  # type: ignore[index]  # a _stats dict too
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
