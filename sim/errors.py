"""Errors of the simulator, under the project's one exception tree."""

from __future__ import annotations

from gaits.errors import SnakectlError


class SimulationError(SnakectlError):
    """The simulator cannot do what it was asked; the message says why."""


class SolverError(SimulationError):
    """The friction solver found no unique body velocity (e.g. a body with nothing on the
    ground and no mass)."""
