"""Speed of the dynamics: the full Turn-in-Place sweep per body model, and one run.

Prints one JSON object:

    {"cores": n, "jobs": n, "sweep": {"continuous": {"wall_s": ..., "cpu_s": ...}, ...},
     "single_run": {"<model>": {"simulated_s": ..., "wall_s": ..., "realtime_factor": ...,
                                "cpu_realtime_factor": ...}},
     "mujoco_body_alone": {"simulated_s": ..., "realtime_factor": ..., ...},
     "mujoco_timestep": {"timestep_s": ..., "smoother" | "fitted_joints":
                         {"omega_deg_s": ..., "omega_fine_deg_s": ..., "change": ...}},
     "lockstep": {"articulated" | "mujoco": {"simulated_s": ..., "wall_s": ..., "cpu_s": ...,
                                       "realtime_factor": ..., "cpu_realtime_factor": ...}}}

The models are continuous, articulated and mujoco (the rigid-body world, one world per
value: its sweep is not batched). ``mujoco_timestep`` is the check behind the world's time
step: ω at Ā = 120 mm over 4 cycles against a 4× finer step (the aim: < 5 %).
``lockstep`` is the whole stack (daemon, CAN, drives, body, poses) on the simulated clock
for the first 60 s of the corridor scenario in each world (the aims: body alone ≥ 50×,
the whole stack ≥ 8× real time).

The sweep is the one ``snakectl sweep tip`` runs: 31 amplitudes × 20 cycles (100 s of
gait each), on all cores (a process pool; amplitudes in lockstep batches of four a
task), with the default discretisation. The machine is shared, so the wall times are
what they were at the time of the run, not a property of the code alone; ``cpu_s`` (this
process and its workers) is the steadier figure.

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

from sim.execution import Engine, ExecutionSettings, open_runner  # noqa: E402
from sim.runs import RunConfig, default_values, run_gait  # noqa: E402
from sim.world import ROBOT_WORLDS, World  # noqa: E402
from snakectl.commands.sweep import sweep  # noqa: E402
from snakectl.config import load_robot  # noqa: E402


def _cpu_s() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + kids.ru_utime + kids.ru_stime


def _body_alone(robot, seconds: float = 100.0) -> dict:
    """The rigid-body world stepped by the smoother's Turn-in-Place joints at Ā = 100 mm,
    the joints prepared beforehand (the single run above also fits them)."""
    from firmware_host.smoother import smoother
    from sim.mujoco_runs import simulate_joints
    from sim.mujoco_world import WorldConfig
    from sim.runs import chain_joints, gait_params

    p = gait_params("tip", 100.0, robot, "mujoco")
    joints = chain_joints("tip", p, robot, RunConfig(servo=smoother))
    world = WorldConfig()
    c0, t0 = time.process_time(), time.perf_counter()
    simulate_joints(robot, world, joints, seconds, float(p.period_s) / 200)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"simulated_s": seconds, "timestep_s": world.timestep_s, "step_s": 0.025,
            "wall_s": round(wall, 3), "cpu_s": round(cpu, 3),
            "realtime_factor": round(seconds / wall, 1),
            "cpu_realtime_factor": round(seconds / cpu, 1)}


def _timestep_check(robot) -> dict:
    """ω at Ā = 120 mm (4 cycles, first left out) at the world's step and a 4× finer one,
    driven by the smoother's command (as the stack drives it) and by the fitted joints."""
    from firmware_host.smoother import smoother
    from sim.mujoco_world import WorldConfig

    base = WorldConfig()
    fine = base.replace(timestep_s=base.timestep_s / 4)
    out = {"timestep_s": base.timestep_s, "cone": base.cone, "solver": base.solver,
           "tolerance": base.tolerance}
    for name, servo in (("smoother", smoother), ("fitted_joints", None)):
        om = [float(run_gait("tip", 120.0, robot, "mujoco", 4,
                             RunConfig(world=w, servo=servo), warmup_cycles=1).xi_mean[2])
              for w in (base, fine)]
        out[name] = {"omega_deg_s": round(om[0], 4), "omega_fine_deg_s": round(om[1], 4),
                     "change": round(om[0] / om[1] - 1.0, 4)}
    return out


def _lockstep(robot, world: World, seconds: float = 60.0) -> dict:
    """The first ``seconds`` of the corridor scenario, whole stack, in one world."""
    from datetime import UTC, datetime

    from gaits.table_store import tables_for
    from planner.pipeline import plan_route
    from planner.plan import encode_plan
    from sim.assembly import SimRobotConfig, WorldSettings
    from snakectl.config import REPO_ROOT, WORLD_MAP_FILES
    from snakectl.lockstep import RigSettings, rig_daemon_config
    from snakectl.mapfiles import load_gait_maps, load_scenario
    from snakectl.scenario import RunSettings, body_every, run_lockstep

    maps = load_gait_maps(WORLD_MAP_FILES[world])
    sc, grid = load_scenario("corridor")
    plan = plan_route(grid, robot, maps, sc.start, sc.goal,
                      datetime.now(UTC).isoformat(timespec="seconds")).plan
    tables = tables_for(robot)
    rate = robot.control_rate_hz
    settings = RunSettings(time_limit_s=seconds, rig=RigSettings(
        robot=SimRobotConfig(body_every=body_every(rate), world=WorldSettings(world)),
        daemon=rig_daemon_config().replace(rate_hz=rate)))
    c0, t0 = time.process_time(), time.perf_counter()
    res = run_lockstep(robot, grid, plan, encode_plan(plan).encode(), sc.goal, tables, maps,
                       REPO_ROOT / "config" / "snake_servo.eds", settings)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return {"scenario": "corridor", "simulated_s": round(res.sim_time_s, 2),
            "wall_s": round(wall, 2), "cpu_s": round(cpu, 2),
            "realtime_factor": round(res.sim_time_s / wall, 1),
            "cpu_realtime_factor": round(res.sim_time_s / cpu, 1)}


def main() -> int:
    robot = load_robot()
    cores = os.cpu_count() or 1
    cfg = RunConfig()
    out: dict = {"cores": cores, "jobs": cores, "steps_per_cycle": cfg.steps_per_cycle,
                 "sweep": {}, "single_run": {}}
    for model in World:
        values = default_values("tip")
        c0, t0 = _cpu_s(), time.perf_counter()
        # a pool per model, shut down (and its processes' CPU time counted) before the reading
        with open_runner(ExecutionSettings(Engine.PROCESSES, cores)) as runner:
            sweep("tip", values, robot, model, 20, 2, cfg, runner)
        out["sweep"][model] = {"runs": len(values), "cycles": 20,
                               "wall_s": round(time.perf_counter() - t0, 2),
                               "cpu_s": round(_cpu_s() - c0, 2)}
        c0, t0 = time.process_time(), time.perf_counter()
        r = run_gait("tip", 100.0, robot, model, 20, cfg)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        out["single_run"][model] = {"amplitude_mm": 100.0, "simulated_s": r.duration_s,
                                    "wall_s": round(wall, 3),
                                    "realtime_factor": round(r.duration_s / wall, 1),
                                    "cpu_realtime_factor": round(r.duration_s / cpu, 1)}
    out["mujoco_body_alone"] = _body_alone(robot)
    out["mujoco_timestep"] = _timestep_check(robot)
    out["lockstep"] = {w.value: _lockstep(robot, w) for w in ROBOT_WORLDS}
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
