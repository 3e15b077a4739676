"""Many independent simulation runs, one task a call, on an engine chosen by name.

A *runner* maps a function over a list of argument tuples and hands the results back **in
the order of the list**, whatever order the tasks finish in, so that a sweep's output
depends on its tasks and not on the engine, the number of workers or the machine's load:
the same seeds give the same numbers, bit for bit, on every engine. ``progress`` hears a
:class:`Progress` each time a task finishes (done/total, rate, ETA, the task's index and
result).

Engines (:class:`Engine`, registered by name in :data:`RUNNERS`; each imported only when
chosen):

- ``serial`` — every task in this process, one after the other.
- ``processes`` — a spawn :class:`concurrent.futures.ProcessPoolExecutor` on this machine,
  ``workers`` processes (default: every core); with one worker or one task, this process.
- ``dask`` — ``dask.distributed``: a :class:`distributed.LocalCluster` of ``workers``
  worker *processes*, one thread each (default: every core), started on the first map and
  stopped at :meth:`Runner.close`; or, with ``scheduler`` (``tcp://host:8786``), the workers
  of an existing cluster, which must run the same version of this project.

Why Dask and not Ray: a task here is one run of several seconds (a MuJoCo run, or a chunk
of a lockstep sweep) with small arguments and a small result, so what an engine must give
is worker processes, a scheduler address to reach more machines, and completions as they
come (:func:`distributed.as_completed`, for progress) — all of which ``distributed`` has.
It is pure Python and pip-light (tornado, msgpack, cloudpickle, psutil, toolz …, a few MB),
where Ray is a large compiled wheel with its own object store, dashboard and raylet
daemons; Ray's strengths (actors, a shared-memory object store for large arrays, GPU
scheduling) are not used by independent runs. A cluster runs ``dask scheduler`` on one
machine and ``dask worker tcp://… --nthreads 1`` on each of the others.

Raises :class:`sim.errors.SimulationError` (a bad setting, an engine that cannot start, a
scheduler that cannot be reached); a task's own exception is raised again in the caller,
and the tasks not yet run are cancelled.
"""

from __future__ import annotations

import os
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from enum import StrEnum
from types import TracebackType
from typing import Any, ClassVar

from sim.errors import SimulationError


class Engine(StrEnum):
    """Where the tasks run (module doc)."""

    SERIAL = "serial"
    PROCESSES = "processes"
    DASK = "dask"


@dataclass(frozen=True)
class ExecutionSettings:
    """The engine, its worker processes (None: every core of this machine) and, for
    ``dask``, the address of an existing scheduler (None: a local cluster)."""

    engine: Engine = Engine.PROCESSES
    workers: int | None = None
    scheduler: str | None = None

    def __post_init__(self) -> None:
        if self.workers is not None and not 1 <= self.workers <= 4096:
            raise SimulationError(f"workers = {self.workers}: must be in 1..4096")
        if self.scheduler is not None and self.engine is not Engine.DASK:
            raise SimulationError(f"a scheduler address ({self.scheduler}) is for the dask "
                                  f"engine, not {self.engine.value}")
        if self.scheduler is not None and self.workers is not None:
            raise SimulationError("workers are for a local cluster; an existing scheduler "
                                  f"({self.scheduler}) has its own")

    @property
    def local_workers(self) -> int:
        """The worker processes on this machine (the default: every core)."""
        return self.workers or os.cpu_count() or 1


@dataclass(frozen=True)
class Progress:
    """One task finished: ``done`` of ``total`` after ``elapsed_s`` of wall time since the
    map began; ``index`` is the task's place in the list and ``result`` what it returned."""

    done: int
    total: int
    elapsed_s: float
    index: int
    result: Any

    @property
    def rate_per_s(self) -> float:
        """Tasks finished per second of wall time so far (0 before any time has passed)."""
        return self.done / self.elapsed_s if self.elapsed_s > 0 else 0.0

    @property
    def eta_s(self) -> float:
        """Wall time left at the rate so far, s (0 when done, inf before any rate)."""
        if self.done >= self.total:
            return 0.0
        rate = self.rate_per_s
        return (self.total - self.done) / rate if rate > 0 else float("inf")


ProgressFn = Callable[[Progress], None]


class Runner(ABC):
    """Maps a function over argument tuples on one engine; a context manager whose exit
    stops whatever the engine started (pools, clusters, connections)."""

    engine: ClassVar[Engine]

    def __init__(self, settings: ExecutionSettings,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.settings = settings
        self._clock = clock

    @property
    def workers(self) -> int:
        """Tasks that can run at once."""
        return self.settings.local_workers

    def map(self, fn: Callable[..., Any], calls: Sequence[tuple[Any, ...]],
            progress: ProgressFn | None = None) -> list[Any]:
        """``[fn(*c) for c in calls]``, in that order, run on this engine. ``fn`` and the
        arguments must pickle (a module-level function, frozen dataclasses, arrays)."""
        calls = list(calls)
        out: list[Any] = [None] * len(calls)
        t0 = self._clock()
        for done, (i, result) in enumerate(self._run(fn, calls), 1):
            out[i] = result
            if progress is not None:
                progress(Progress(done, len(calls), self._clock() - t0, i, result))
        return out

    @abstractmethod
    def _run(self, fn: Callable[..., Any], calls: list[tuple[Any, ...]]
             ) -> Iterator[tuple[int, Any]]:
        """(index, result) of every call, in the order they finish (the one hook)."""

    def close(self) -> None:  # noqa: B027 (a hook most runners need, the serial one not)
        """Stop what this runner started (nothing for the serial runner)."""

    def __enter__(self) -> Runner:
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


class SerialRunner(Runner):
    """Every task in this process, in order."""

    engine = Engine.SERIAL

    @property
    def workers(self) -> int:
        return 1

    def _run(self, fn: Callable[..., Any], calls: list[tuple[Any, ...]]
             ) -> Iterator[tuple[int, Any]]:
        for i, c in enumerate(calls):
            yield i, fn(*c)


class ProcessRunner(Runner):
    """A spawn process pool on this machine, started on the first map that needs it and
    kept for the runner's life (a spawned worker imports numpy and MuJoCo afresh)."""

    engine = Engine.PROCESSES

    def __init__(self, settings: ExecutionSettings,
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(settings, clock)
        self._pool: Any = None

    def _run(self, fn: Callable[..., Any], calls: list[tuple[Any, ...]]
             ) -> Iterator[tuple[int, Any]]:
        if self.workers <= 1 or len(calls) <= 1:
            for i, c in enumerate(calls):
                yield i, fn(*c)
            return
        from concurrent.futures import as_completed

        if self._pool is None:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                             mp_context=multiprocessing.get_context("spawn"))
        futures = {self._pool.submit(fn, *c): i for i, c in enumerate(calls)}
        try:
            for fut in as_completed(futures):
                yield futures[fut], fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskRunner(Runner):
    """``dask.distributed``: a local cluster of worker processes (one thread each), or an
    existing scheduler; connected on the first map, closed by :meth:`close`."""

    engine = Engine.DASK
    #: how long to wait for an existing scheduler to answer
    CONNECT_TIMEOUT_S = 10.0
    #: the local cluster's settings: no statistical profiler (it samples every worker's
    #: stack every 10 ms) and its event loops' watchdog ticking every second, not every
    #: 20 ms — both run even when idle; a 2-worker cluster sitting idle took 13 % of a core
    #: of this machine, 4 % without them (bench/sweep_engines.py's machine, 2026-12-22)
    LOCAL_CONFIG: ClassVar[dict[str, object]] = {
        "distributed.worker.profile.enabled": False, "distributed.admin.tick.interval": "1s"}

    def __init__(self, settings: ExecutionSettings,
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(settings, clock)
        self._cluster: Any = None
        self._client: Any = None

    @property
    def workers(self) -> int:
        if self.settings.scheduler is not None:
            return len(self.client().scheduler_info().get("workers", {})) or 1
        return self.settings.local_workers

    def client(self) -> Any:
        """The :class:`distributed.Client` (started or connected on first use)."""
        if self._client is not None:
            return self._client
        try:
            import distributed
        except ImportError as exc:  # a dependency: only a broken install lacks it
            raise SimulationError(f"the dask engine needs the 'distributed' package ({exc})"
                                  ) from None
        address = self.settings.scheduler
        try:
            if address is None:
                import dask

                with dask.config.set(self.LOCAL_CONFIG):  # the workers get it as they start
                    self._cluster = distributed.LocalCluster(
                        n_workers=self.settings.local_workers, threads_per_worker=1,
                        processes=True, dashboard_address=None)
                self._client = distributed.Client(self._cluster)
            else:
                self._client = distributed.Client(address, timeout=self.CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError, RuntimeError) as exc:
            # RuntimeError: a worker that did not start (e.g. a script without a
            # ``if __name__ == "__main__"`` guard, which every spawned process re-runs)
            self.close()
            where = f"the Dask scheduler at {address}" if address else "a local Dask cluster"
            raise SimulationError(f"cannot reach {where}: {exc}") from None
        return self._client

    def _run(self, fn: Callable[..., Any], calls: list[tuple[Any, ...]]
             ) -> Iterator[tuple[int, Any]]:
        from distributed import as_completed

        client = self.client()
        # pure=False: two equal calls are two tasks (each is counted and reported)
        futures = [client.submit(fn, *c, pure=False) for c in calls]
        index = {f.key: i for i, f in enumerate(futures)}
        try:  # with_results: the results come in batches, not one round trip each
            for fut, result in as_completed(futures, with_results=True):
                yield index[fut.key], result
        finally:
            client.cancel(futures)

    def close(self) -> None:
        client, cluster = self._client, self._cluster
        self._client = self._cluster = None
        try:
            if client is not None:
                client.close()
        finally:
            if cluster is not None:
                cluster.close()


RUNNERS: dict[Engine, type[Runner]] = {r.engine: r for r in (SerialRunner, ProcessRunner,
                                                               DaskRunner)}


def open_runner(settings: ExecutionSettings | None = None,
                clock: Callable[[], float] = time.monotonic) -> Runner:
    """The runner of ``settings.engine`` (default: processes on every core); use it as a
    context manager."""
    settings = settings or ExecutionSettings()
    return RUNNERS[settings.engine](settings, clock)
