"""Errors of the planner, all under :class:`~gaits.errors.SnakectlError`.

- :class:`OccupancyMapError` — a map_server YAML/image or a scenario that breaks a rule.
- :class:`PlanningError` — no plan: :class:`StartInCollision`, :class:`GoalInCollision`,
  :class:`GoalUnreachable`, or a solver failure.
- :class:`PlanValidationError` — a plan that fails decoding; ``reasons`` lists every problem.
"""

from __future__ import annotations

from collections.abc import Sequence

from gaits.errors import ConfigError, SnakectlError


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
    """A plan broke the schema; :attr:`reasons` holds one line per problem (field: value: rule)."""

    def __init__(self, reasons: Sequence[str]) -> None:
        self.reasons = tuple(reasons)
        head = f"plan rejected ({len(self.reasons)} problem{'s' if len(self.reasons) != 1 else ''})"
        super().__init__(head + ": " + "; ".join(self.reasons[:20])
                         + ("; …" if len(self.reasons) > 20 else ""))
