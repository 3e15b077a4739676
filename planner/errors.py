"""Errors of the planner, all under :class:`~gaits.errors.SnakectlError`.

- :class:`OccupancyMapError` — a map_server YAML/image or a scenario that breaks a rule.
- :class:`PlanningError` — no plan: :class:`StartInCollision`, :class:`GoalInCollision`,
  :class:`GoalUnreachable`, or a solver failure.
- :class:`PlanValidationError` — a plan that fails decoding; ``reasons`` lists every problem.
"""

from __future__ import annotations

from collections.abc import Sequence

from gaits.errors import ConfigError, Problem, SnakectlError


class OccupancyMapError(ConfigError):
    """A malformed occupancy map or scenario: names the field, the value and the rule."""


class PlanningError(SnakectlError, RuntimeError):
    """The planner cannot produce a plan; the message says why, with the values involved."""


class StartInCollision(PlanningError):
    """The body at the start pose overlaps an obstacle (or leaves the map)."""


class GoalInCollision(PlanningError):
    """The goal lies in an obstacle, or the body fits there at no heading."""


class GoalUnreachable(PlanningError):
    """No collision-free path for the body joins the start to the goal."""


class PlanValidationError(SnakectlError, ValueError):
    """A plan broke a rule; :attr:`problems` holds every problem as a
    :class:`~gaits.errors.Problem` (field, value, rule), :attr:`reasons` the same as text
    lines for printing."""

    def __init__(self, problems: Sequence[Problem]) -> None:
        self.problems = tuple(problems)
        self.reasons = tuple(str(p) for p in self.problems)
        n = len(self.problems)
        head = f"plan rejected ({n} problem{'s' if n != 1 else ''})"
        super().__init__(head + ": " + "; ".join(self.reasons[:20])
                         + ("; …" if len(self.reasons) > 20 else ""))
