"""Speed of the dynamics: the full Turn-in-Place sweep per body model, and one run.

Prints one JSON object:

    {"cores": n, "jobs": n, "sweep": {"continuous": {"wall_s": ..., "cpu_s": ...}, ...},
     "single_run": {"<model>": {"simulated_s": ..., "wall_s": ..., "realtime_factor": ...}}}

The sweep is the one ``snakectl sweep tip`` runs: 31 amplitudes × 20 cycles (100 s of
gait each), on all cores (amplitudes in lockstep batches per process), with the default
discretisation. The machine is shared, so the
wall times are what they were at the time of the run, not a property of the code alone;
``cpu_s`` (this process and its workers) is the steadier figure.

Run: ``.venv/bin/python bench/sim.py`` (or ``make bench``).
"""

from __future__ import annotations

import json
import os
import resource
import sys
import time
from pathlib import Path

# this file is bench/sim.py: keep its folder off the path, or it hides the `sim` package
_HERE = Path(__file__).resolve().parent
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != _HERE]

from sim.runs import RunConfig, default_values, run_gait  # noqa: E402
from snakectl.commands.sweep import sweep  # noqa: E402
from snakectl.config import load_robot  # noqa: E402


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def main() -> int:
    robot = load_robot()
    cores = os.cpu_count() or 1
    cfg = RunConfig()
    out: dict = {"cores": cores, "jobs": cores, "steps_per_cycle": cfg.steps_per_cycle,
                 "sweep": {}, "single_run": {}}
    for model in ("continuous", "articulated"):
        values = default_values("tip")
        c0, t0 = _cpu_s(), time.perf_counter()
        sweep("tip", values, robot, model, 20, 2, cfg, cores)
        out["sweep"][model] = {"runs": len(values), "cycles": 20,
                               "wall_s": round(time.perf_counter() - t0, 2),
                               "cpu_s": round(_cpu_s() - c0, 2)}
        t0 = time.perf_counter()
        r = run_gait("tip", 100.0, robot, model, 20, cfg)
        wall = time.perf_counter() - t0
        out["single_run"][model] = {"amplitude_mm": 100.0, "simulated_s": r.duration_s,
                                    "wall_s": round(wall, 3),
                                    "realtime_factor": round(r.duration_s / wall, 1)}
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
