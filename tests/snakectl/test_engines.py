"""The same sweep on every engine gives the same JSON, byte for byte: ``snakectl sweep`` on
a Dask cluster (a local one the command starts, and an existing one reached by
``--scheduler``, where a task's error comes back as raised) and on the old ``--jobs``
spelling against ``--engine serial``;
``snakectl compare turns`` on Dask against serial (with the long runs). No worker process
outlives its command."""

from __future__ import annotations

import io
import json
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import psutil
import pytest

from sim.errors import SimulationError
from sim.execution import Engine, ExecutionSettings, open_runner
from snakectl.cli import main
from tests.support.tasks import refuse

# the quasi-static Rectilinear sweep: 13 values, 4 tasks, about a second on one core
SWEEP = ["sweep", "rectilinear", "--cycles", "2", "--warmup", "1", "--steps-per-cycle", "60",
         "--quasi-static", "--json"]


def _run(argv: list[str]) -> tuple[str, str]:
    so, se = io.StringIO(), io.StringIO()
    with redirect_stdout(so), redirect_stderr(se):
        assert main(argv) == 0, se.getvalue()
    return so.getvalue(), se.getvalue()


def _workers() -> set[int]:
    """This process's spawned workers (multiprocessing's resource tracker, which lives as
    long as this process whatever started it, is not one)."""
    return {p.pid for p in psutil.Process().children(recursive=True)
            if "spawn_main" in " ".join(p.cmdline())}


def test_a_sweep_on_dask_is_the_serial_sweep_byte_for_byte(tmp_path: Path) -> None:
    before = _workers()
    serial, _ = _run([*SWEEP, "--engine", "serial", "--out", str(tmp_path / "s.json")])
    dask, err = _run([*SWEEP, "--engine", "dask", "--workers", "2",
                      "--out", str(tmp_path / "d.json")])
    assert dask == serial
    assert (tmp_path / "d.json").read_bytes() == (tmp_path / "s.json").read_bytes()
    assert len(json.loads(dask)["points"]) == 13
    assert "on dask (2 worker(s))" in err
    assert "[4/4]" in err and "/s, ETA" in err  # progress: done/total, rate, ETA
    assert _workers() <= before  # the local cluster is gone
    old, err = _run([*SWEEP, "--jobs", "1", "--out", str(tmp_path / "j.json")])
    assert old == serial
    assert "--jobs is deprecated; use --workers" in err


def test_a_sweep_on_an_existing_scheduler_is_the_serial_sweep(tmp_path: Path) -> None:
    from distributed import Client, LocalCluster

    serial, _ = _run([*SWEEP, "--engine", "serial", "--out", str(tmp_path / "s.json")])
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        dask, err = _run([*SWEEP, "--scheduler", cluster.scheduler_address,
                          "--out", str(tmp_path / "d.json")])
        # the command closed its connection, not the cluster it did not start
        with Client(cluster) as client:
            assert len(client.scheduler_info()["workers"]) == 1
        # a task's error on a worker is raised here, as it was raised there
        with open_runner(ExecutionSettings(Engine.DASK, scheduler=cluster.scheduler_address)
                         ) as runner, pytest.raises(SimulationError, match="x = 3: refused"):
            runner.map(refuse, [(x,) for x in range(6)])
    assert dask == serial
    assert "on dask (1 worker(s))" in err


def test_bad_engine_options_are_refused_by_name(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([*SWEEP, "--engine", "processes", "--scheduler", "tcp://127.0.0.1:9"]) == 2
    assert "for the dask engine, not processes" in capsys.readouterr().err
    assert main([*SWEEP, "--workers", "0"]) == 2
    assert "workers = 0" in capsys.readouterr().err


@pytest.mark.mujoco
@pytest.mark.e2e
def test_compare_turns_on_dask_is_the_serial_comparison_byte_for_byte() -> None:
    # two gaits of the quick grid: 2 x (2 grid points + 2 seeds) MuJoCo runs, twice
    argv = ["compare", "turns", "--quick", "--gaits", "tip,cmu-turn", "--json"]
    serial, _ = _run([*argv, "--engine", "serial"])
    dask, err = _run([*argv, "--engine", "dask", "--workers", "2"])
    assert dask == serial
    assert "[8/8]" in err
    assert [r["gait"] for r in json.loads(dask)["rows"]] == ["tip", "cmu-turn"]
