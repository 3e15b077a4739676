"""Small task functions for the execution tests: module-level, so that a spawned process or
a Dask worker can import them by name."""

from __future__ import annotations

import time

from sim.errors import SimulationError


def slow_square(x: int, sleep_s: float) -> int:
    """``x²`` after ``sleep_s`` of wall time (to make tasks finish out of order)."""
    time.sleep(sleep_s)
    return x * x


def refuse(x: int) -> int:
    """``x``, except 3, which is refused as a user error would be."""
    if x == 3:
        raise SimulationError(f"x = {x}: refused")
    return x
