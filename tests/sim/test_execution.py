"""The runners of :mod:`sim.execution`: results in task order whatever order the tasks finish
in, progress counted from the clock given, a task's error raised in the caller, settings
that do not go together refused by name."""

from __future__ import annotations

import itertools

import pytest

from sim.errors import SimulationError
from sim.execution import Engine, ExecutionSettings, Progress, SerialRunner, open_runner
from tests.support.tasks import refuse, slow_square


def test_a_process_pool_gives_results_in_task_order_though_they_finish_out_of_it() -> None:
    # the first task sleeps longest: with two workers it finishes after the others
    calls = [(0, 1.2), (1, 0.0), (2, 0.0), (3, 0.0), (4, 0.0)]
    seen: list[Progress] = []
    with open_runner(ExecutionSettings(Engine.PROCESSES, workers=2)) as runner:
        out = runner.map(slow_square, calls, seen.append)
    assert out == [0, 1, 4, 9, 16]
    assert [p.done for p in seen] == [1, 2, 3, 4, 5]
    assert all(p.total == 5 for p in seen)
    order = [p.index for p in seen]
    assert sorted(order) == [0, 1, 2, 3, 4] and order[-1] == 0  # out of order, all there
    assert all(p.result == p.index ** 2 for p in seen)


def test_progress_rate_and_eta_follow_the_clock() -> None:
    ticks = itertools.count(0.0, 2.0)  # 2 s of wall time pass per task
    seen: list[Progress] = []
    runner = SerialRunner(ExecutionSettings(Engine.SERIAL), clock=lambda: next(ticks))
    assert runner.map(slow_square, [(1, 0.0), (2, 0.0), (3, 0.0), (4, 0.0)],
                      seen.append) == [1, 4, 9, 16]
    assert [p.elapsed_s for p in seen] == [2.0, 4.0, 6.0, 8.0]
    assert [p.rate_per_s for p in seen] == [0.5, 0.5, 0.5, 0.5]
    assert [p.eta_s for p in seen] == [6.0, 4.0, 2.0, 0.0]  # 3, 2, 1, 0 tasks at 2 s each
    assert Progress(0, 4, 0.0, 0, None).eta_s == float("inf")


@pytest.mark.parametrize("engine", [Engine.SERIAL, Engine.PROCESSES])
def test_a_task_s_error_is_raised_in_the_caller(engine: Engine) -> None:
    with open_runner(ExecutionSettings(engine, workers=2)) as runner, \
            pytest.raises(SimulationError, match="x = 3: refused"):
        runner.map(refuse, [(x,) for x in range(6)])


def test_settings_that_do_not_go_together_are_refused_by_name() -> None:
    with pytest.raises(SimulationError, match="workers = 0"):
        ExecutionSettings(Engine.PROCESSES, workers=0)
    with pytest.raises(SimulationError, match="for the dask engine, not processes"):
        ExecutionSettings(Engine.PROCESSES, scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(SimulationError, match="has its own"):
        ExecutionSettings(Engine.DASK, workers=2, scheduler="tcp://127.0.0.1:8786")


def test_an_unreachable_scheduler_is_named() -> None:
    runner = open_runner(ExecutionSettings(Engine.DASK, scheduler="tcp://127.0.0.1:9"))
    runner.CONNECT_TIMEOUT_S = 1.0  # the default waits 10 s
    with runner, pytest.raises(SimulationError, match=r"tcp://127\.0\.0\.1:9"):
        runner.map(slow_square, [(1, 0.0)])
