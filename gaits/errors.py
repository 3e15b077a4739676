"""The project's one exception tree.

Every error a user can cause is a :class:`SnakectlError`; its message names what was
wrong, the value and the limit or rule it broke, so a caller (the command line, the
daemon, a plan upload) can report it and carry on.

- :class:`ConfigError` — a robot description or configuration file that breaks a rule.
- :class:`GaitParameterError` — a gait parameter that is not finite or past its limit.
- :class:`FitError` — a body curve the joint chain cannot follow within the joint limits.

The subclasses are also :class:`ValueError` so generic callers that catch bad values keep
working.
"""

from __future__ import annotations


class SnakectlError(Exception):
    """Base of every error the project raises on purpose."""


class ConfigError(SnakectlError, ValueError):
    """A configuration value breaks a rule: the message names the key, the value and the rule."""

    def __init__(self, key: str, value: object, rule: str, source: str | None = None) -> None:
        self.key = key
        self.value = value
        self.rule = rule
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key} = {value!r}: {rule}")


class GaitParameterError(SnakectlError, ValueError):
    """A gait parameter is not finite or lies outside its limits."""

    def __init__(self, name: str, value: object, low: float = float("nan"),
                 high: float = float("nan"), unit: str = "", rule: str | None = None) -> None:
        self.name = name
        self.value = value
        self.low = low
        self.high = high
        self.unit = unit
        if rule is not None:  # a parameter that is not a number in a range
            super().__init__(f"{name} = {value!r}: {rule}")
            return
        super().__init__(
            f"{name} = {value!r} {unit} is outside the allowed range [{low:g}, {high:g}] {unit}"
        )


class FitError(SnakectlError, ValueError):
    """The joint chain cannot follow a body curve (a joint would pass its limit)."""


def check_range(name: str, value: float, low: float, high: float, unit: str) -> float:
    """Return ``value`` as float if finite and within ``[low, high]``, else raise.

    Raises:
        GaitParameterError: naming the parameter, the value and the range.
    """
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise GaitParameterError(name, value, low, high, unit) from None  # type: ignore[arg-type]
    if not (low <= v <= high):  # also false for NaN
        raise GaitParameterError(name, v, low, high, unit)
    return v
