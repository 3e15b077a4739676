"""Running the cycle: on the wall clock (monotonic deadlines) or on a stepped simulated clock.

The controller never reads a clock; these runners decide what time it is and hand it over.

- :class:`WallLoop` — absolute deadlines ``t0 + k·period`` on ``time.monotonic`` (no drift),
  a missed deadline counted as an overrun and skipped rather than caught up in a burst.
  Where the system allows it: real-time scheduling (SCHED_FIFO), a fixed CPU, and the
  garbage collector kept out of the cycle (frozen at start, young generations collected in
  the slack after a cycle). Each step says whether it was applied — a plain loop otherwise.
- :class:`SimulatedLoop` — time advances by exactly one period per cycle, as fast as the
  machine can go; a ``between`` hook lets a simulator move in lockstep.

:class:`LoopStats` keeps period, compute time and overruns (the runner measures them with
its own timer; in simulation the period is exact and only compute time is measured).
"""

from __future__ import annotations

import gc
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np


class _Window:
    """The last ``size`` values of a series, in a preallocated array (no per-value object,
    and a summary reads the array as it is instead of converting a deque of floats)."""

    __slots__ = ("_buf", "_n", "_next")

    def __init__(self, size: int) -> None:
        self._buf = np.empty(size)
        self._n = 0
        self._next = 0

    def append(self, value: float) -> None:
        self._buf[self._next] = value
        self._next = (self._next + 1) % self._buf.size
        self._n = min(self._n + 1, self._buf.size)

    def __len__(self) -> int:
        return self._n

    def values(self) -> np.ndarray:
        """The values held, oldest first."""
        if self._n < self._buf.size:
            return self._buf[:self._n]
        return np.roll(self._buf, -self._next)

    def unordered(self) -> np.ndarray:
        """The values held in no particular order (a view: no copy), for figures that do
        not depend on it (mean, maximum, quantiles)."""
        return self._buf[:self._n]


@dataclass
class LoopStats:
    """Period and compute time of the last ``window`` cycles, and counts over the whole run."""

    nominal_s: float
    window: int = 6000
    cycles: int = 0
    overruns: int = 0
    periods_s: _Window = field(init=False)
    compute_s: _Window = field(init=False)

    def __post_init__(self) -> None:
        self.periods_s = _Window(self.window)
        self.compute_s = _Window(self.window)

    def add(self, period_s: float | None, compute_s: float, overrun: bool) -> None:
        self.cycles += 1
        self.overruns += int(overrun)
        if period_s is not None:
            self.periods_s.append(period_s)
        self.compute_s.append(compute_s)

    def summary(self) -> dict[str, float | int]:
        """Figures in ms (keys say so), over the window. The daemon's status reads it ten
        times a second on the cycle's thread: one partial sort for both quantiles of a
        series (:func:`quantiles`), not a whole ``np.percentile``."""
        out: dict[str, float | int] = {"cycles": self.cycles, "overruns": self.overruns,
                                       "nominal_period_ms": self.nominal_s * 1e3}
        if len(self.periods_s):
            p = self.periods_s.unordered()
            jit = np.abs(p - self.nominal_s)
            j50, j99 = quantiles(jit, (0.5, 0.99))
            out |= {"period_ms_mean": float(p.mean() * 1e3), "period_ms_max": float(p.max() * 1e3),
                    "jitter_ms_median": j50 * 1e3, "jitter_ms_p99": j99 * 1e3,
                    "jitter_ms_max": float(jit.max() * 1e3)}
        if len(self.compute_s):
            c = self.compute_s.unordered()
            c50, c99 = quantiles(c, (0.5, 0.99))
            out |= {"compute_ms_median": c50 * 1e3, "compute_ms_p99": c99 * 1e3,
                    "compute_ms_max": float(c.max() * 1e3)}
        return out


def quantiles(a: np.ndarray, qs: tuple[float, ...]) -> list[float]:
    """``np.percentile(a, 100 * q)`` for each ``q`` (its default, linear method: the same
    numbers), from one ``np.partition`` on the neighbours they need: several times cheaper
    on a few thousand values."""
    n = a.size
    pos = [q * (n - 1) for q in qs]
    lo = [min(int(x), n - 1) for x in pos]
    hi = [min(i + 1, n - 1) for i in lo]
    part = np.partition(a, sorted(set(lo + hi)))
    out = []
    for x, i, j in zip(pos, lo, hi, strict=True):
        va, vb, t = float(part[i]), float(part[j]), x - i
        d = vb - va  # numpy's lerp: from the nearer end, exact at both ends
        out.append(vb - d * (1.0 - t) if t >= 0.5 else va + d * t)
    return out


@dataclass(frozen=True)
class RealtimeReport:
    """Which of the real-time measures the system allowed."""

    sched_fifo: bool
    cpu: int | None
    gc_frozen: bool
    notes: tuple[str, ...]


#: how long a thread may keep the interpreter when another asks for it (Python's default is
#: 5 ms). The loop gives the interpreter up at every CAN send and waits this long, at worst,
#: to get it back from a Zenoh callback or the reply thread; at 5 ms a burst of uploads cost
#: the loop whole periods (measured: bench/robustness.py), at 0.5 ms a tenth of that.
SWITCH_INTERVAL_S = 0.0005


def apply_realtime(priority: int = 50, cpu: int | None = None) -> RealtimeReport:
    """Ask for SCHED_FIFO and a CPU; freeze the garbage collector; shorten the
    interpreter's switch interval (:data:`SWITCH_INTERVAL_S`). Never raises."""
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    notes = []
    fifo = False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        fifo = True
    except (AttributeError, PermissionError, OSError) as exc:
        notes.append(f"SCHED_FIFO refused ({exc.__class__.__name__}): plain scheduling")
    pinned = None
    if cpu is not None:
        try:
            os.sched_setaffinity(0, {cpu})
            pinned = cpu
        except (AttributeError, OSError) as exc:
            notes.append(f"CPU affinity {cpu} refused ({exc}): any CPU")
    gc.collect()
    gc.freeze()  # what exists now is never scanned again
    gc.disable()  # young generations are collected by the loop, in its slack
    return RealtimeReport(fifo, pinned, True, tuple(notes))


def end_realtime() -> None:
    """Undo :func:`apply_realtime`'s garbage collector set-up once the loop has stopped:
    what it froze can be collected again (at the latest at exit, before the native
    extensions are torn down)."""
    gc.unfreeze()
    gc.enable()


def raise_threads(name_prefix: str, priority: int) -> list[str]:
    """Give the running threads whose name starts with ``name_prefix`` SCHED_FIFO at
    ``priority``; the names of those it could. Never raises.

    For the CAN receive thread (python-can's ``Notifier for bus …``), one step below the
    loop: it stamps the drives' heartbeats, and on a loaded machine a receive thread at
    plain priority stamps them late enough to declare a live drive lost.
    """
    done = []
    for t in threading.enumerate():
        if t.name.startswith(name_prefix) and t.native_id is not None:
            try:
                os.sched_setscheduler(t.native_id, os.SCHED_FIFO, os.sched_param(priority))
                done.append(t.name)
            except (AttributeError, PermissionError, OSError):
                pass
    return done


class WallLoop:
    """Call ``cycle(t)`` at ``rate_hz`` on monotonic deadlines until ``stop`` is set."""

    def __init__(self, rate_hz: float, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.period_s = 1.0 / rate_hz
        self.clock = clock
        self.sleep = sleep
        self.stats = LoopStats(self.period_s)
        self.stop = threading.Event()

    def run(self, cycle: Callable[[float], object], duration_s: float | None = None,
            collect_gc: bool = True) -> LoopStats:
        period = self.period_s
        t0 = self.clock()
        k = 0
        last_start: float | None = None
        while not self.stop.is_set():
            deadline = t0 + k * period
            now = self.clock()
            if now < deadline:
                self._sleep_until(deadline)
            start = self.clock()
            cycle(deadline)  # the cycle's time is its deadline: the schedule, not the jitter
            end = self.clock()
            overrun = end - deadline > period
            self.stats.add(None if last_start is None else start - last_start, end - start,
                           overrun)
            last_start = start
            k += 1
            if overrun:  # skip the deadlines already missed instead of bursting through them
                k = max(k, int((self.clock() - t0) / period) + 1)
            if collect_gc and gc.isenabled() is False and self.clock() < t0 + k * period - 2e-3:
                gc.collect(0)
            if duration_s is not None and deadline - t0 >= duration_s:
                break
        return self.stats

    def _sleep_until(self, deadline: float) -> None:
        # clock_nanosleep-backed time.sleep wakes within ~0.1 ms here; no spinning, which
        # would steal the core the bus and the drives need
        left = deadline - self.clock()
        while left > 0:
            self.sleep(left)
            left = deadline - self.clock()


class SimulatedLoop:
    """Step the cycle on simulated time: exactly one period per cycle, no waiting."""

    def __init__(self, rate_hz: float, t0_s: float = 0.0,
                 timer: Callable[[], float] = time.perf_counter) -> None:
        self.period_s = 1.0 / rate_hz
        self.t_s = t0_s
        self.timer = timer
        self.stats = LoopStats(self.period_s)

    def run(self, cycle: Callable[[float], object], duration_s: float,
            between: Callable[[float, float], None] | None = None) -> LoopStats:
        """Run ``duration_s`` of simulated time; ``between(t, dt)`` advances a simulator."""
        n = round(duration_s / self.period_s)
        for _ in range(n):
            start = self.timer()
            cycle(self.t_s)
            self.stats.add(self.period_s, self.timer() - start, False)
            if between is not None:
                between(self.t_s, self.period_s)
            self.t_s += self.period_s
        return self.stats
