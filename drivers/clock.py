"""Clocks the daemon, the CAN master and the simulated drives can share.

:class:`SimClock` is simulated time: it moves only when told (:meth:`advance`, or
:meth:`sleep` in the blocking helpers such as the master's bring-up, which then also yields
a little wall time so that frames on other threads can arrive).
"""

from __future__ import annotations

import threading
import time


class SimClock:
    """Simulated time in seconds, advanced by its owner; callable like ``time.monotonic``."""

    def __init__(self, t0_s: float = 0.0, yield_s: float = 2e-4) -> None:
        self._t = float(t0_s)
        self._lock = threading.Lock()
        self.yield_s = yield_s

    def __call__(self) -> float:
        return self._t

    def set(self, t_s: float) -> None:
        with self._lock:
            self._t = float(t_s)

    def advance(self, dt_s: float) -> float:
        with self._lock:
            self._t += dt_s
            return self._t

    def sleep(self, dt_s: float) -> None:
        """Advance by ``dt_s`` and give other threads a moment of wall time."""
        self.advance(max(dt_s, 0.0))
        time.sleep(self.yield_s)
