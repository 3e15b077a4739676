"""A sweep on a Dask cluster: six Turn-in-Place amplitudes on the dynamics, one task each,
on a local cluster of two worker processes, then in this process — the same numbers.

With a real cluster, give its scheduler instead: ``ExecutionSettings(Engine.DASK,
scheduler="tcp://host:8786")`` (or ``snakectl sweep tip --scheduler tcp://host:8786``).
A spawned worker imports this file again, hence the ``__main__`` guard."""

from sim.execution import Engine, ExecutionSettings, open_runner
from sim.runs import RunConfig, sweep_point
from snakectl.config import load_robot


def main() -> None:
    robot = load_robot()
    cfg = RunConfig(steps_per_cycle=50)
    calls = [("tip", a, robot, "continuous", 2, 1, cfg) for a in (-120, -80, -40, 40, 80, 120)]
    with open_runner(ExecutionSettings(Engine.DASK, workers=2)) as runner:
        on_dask = runner.map(sweep_point, calls,
                             lambda p: print(f"  [{p.done}/{p.total}] {p.rate_per_s:.1f}/s"))
    with open_runner(ExecutionSettings(Engine.SERIAL)) as runner:
        here = runner.map(sweep_point, calls)
    for p in on_dask:
        print(f"Ā = {p['param']:+5.0f} mm: ω = {p['xi_omega_deg_s']:+.3f} deg/s")
    print("the same as in this process:", on_dask == here)


if __name__ == "__main__":
    main()
