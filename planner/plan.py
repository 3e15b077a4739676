"""The plan type and its JSON codec (schema ``snakectl.plan/1``).

A plan is what the planner sends and the daemon stores::

    {"version": "snakectl.plan/1", "robot": "snake1", "created": "2026-01-01T00:00:00+00:00",
     "map": "rooms",
     "waypoints": [{"t_s": 0.0, "x_mm": 0.0, "y_mm": 0.0, "theta_deg": 90.0,
                    "gait": "RL", "param": 0.0}, ...]}

``param`` is κ in 1/mm for ``RL`` and Ā in mm for ``TiP``. Waypoint i's gait and parameter are
the command that brings the robot from waypoint i−1 to waypoint i by ``t_s``; waypoint 0 is the
start pose (its command is never run). θ is unwrapped (it may pass ±180°).

:func:`decode_plan` checks everything and, on any problem, raises
:class:`~planner.errors.PlanValidationError` listing every problem as ``field: value: rule``.
Nothing half-valid is returned.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime
from itertools import pairwise
from typing import Any, Literal

from gaits.maps import PARAMETERS
from planner.errors import PlanValidationError

PLAN_VERSION = "snakectl.plan/1"
MAX_WAYPOINTS = 100_000
MAX_TEXT_BYTES = 16_000_000
MAX_COORD_MM = 1.0e7
MAX_THETA_DEG = 1.0e6
MAX_TIME_S = 1.0e7
GaitName = Literal["RL", "TiP"]
#: plan gait name → (parameter limits, unit)
PARAM_LIMITS: dict[str, tuple[float, float, str]] = {
    "RL": (PARAMETERS["rectilinear"][1], PARAMETERS["rectilinear"][2], "1/mm"),
    "TiP": (PARAMETERS["tip"][1], PARAMETERS["tip"][2], "mm"),
}
_WP_KEYS = ("t_s", "x_mm", "y_mm", "theta_deg", "gait", "param")
_TOP_KEYS = ("version", "robot", "created", "map", "waypoints")


@dataclass(frozen=True, slots=True)
class Waypoint:
    t_s: float
    x_mm: float
    y_mm: float
    theta_deg: float
    gait: GaitName
    param: float


@dataclass(frozen=True)
class Plan:
    """A checked multi-gait plan. Build one with :func:`decode_plan` or the planner."""

    robot: str
    created: str
    map: str
    waypoints: tuple[Waypoint, ...]
    version: str = PLAN_VERSION

    @property
    def duration_s(self) -> float:
        return self.waypoints[-1].t_s - self.waypoints[0].t_s

    @property
    def length_mm(self) -> float:
        w = self.waypoints
        return float(sum(math.hypot(b.x_mm - a.x_mm, b.y_mm - a.y_mm)
                         for a, b in pairwise(w)))

    @property
    def gait_switches(self) -> int:
        """Number of changes of gait between consecutive commands (waypoints 1…n)."""
        g = [p.gait for p in self.waypoints[1:]]
        return sum(1 for a, b in pairwise(g) if a != b)

    def to_mapping(self) -> dict[str, Any]:
        return {"version": self.version, "robot": self.robot, "created": self.created,
                "map": self.map,
                "waypoints": [{"t_s": w.t_s, "x_mm": w.x_mm, "y_mm": w.y_mm,
                               "theta_deg": w.theta_deg, "gait": w.gait, "param": w.param}
                              for w in self.waypoints]}


def encode_plan(plan: Plan, indent: int | None = None) -> str:
    """JSON text of a plan (``allow_nan`` off: a plan with NaN cannot be encoded)."""
    return json.dumps(plan.to_mapping(), indent=indent, allow_nan=False)


def _is_num(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _check_str(data: Mapping[str, Any], key: str, limit: int, out: list[str]) -> None:
    v = data.get(key)
    if not isinstance(v, str) or not v:
        out.append(f"{key}: {v!r}: must be a non-empty string")
    elif len(v) > limit:
        out.append(f"{key}: {len(v)} characters: must be at most {limit}")


def validate_plan_mapping(data: Any) -> list[str]:
    """Every problem of a parsed plan, one line each; empty when the plan is valid."""
    out: list[str] = []
    if not isinstance(data, Mapping):
        return [f"plan: {type(data).__name__}: must be a JSON object"]
    for key in data:
        if key not in _TOP_KEYS:
            out.append(f"{key!s}: unknown field: allowed are {', '.join(_TOP_KEYS)}")
    if data.get("version") != PLAN_VERSION:
        out.append(f"version: {data.get('version')!r}: must be {PLAN_VERSION!r}")
    _check_str(data, "robot", 64, out)
    _check_str(data, "map", 256, out)
    _check_str(data, "created", 64, out)
    created = data.get("created")
    if isinstance(created, str) and 0 < len(created) <= 64:
        try:
            datetime.fromisoformat(created)
        except ValueError:
            out.append(f"created: {created!r}: must be an ISO 8601 date and time")
    wps = data.get("waypoints")
    if not isinstance(wps, list):
        out.append(f"waypoints: {type(wps).__name__}: must be a list")
        return out
    if not 1 <= len(wps) <= MAX_WAYPOINTS:
        out.append(f"waypoints: {len(wps)} waypoints: must hold 1..{MAX_WAYPOINTS}")
        if len(wps) > MAX_WAYPOINTS:
            return out
    prev_t: float | None = None
    for i, w in enumerate(wps):
        f = f"waypoints[{i}]"
        if not isinstance(w, Mapping):
            out.append(f"{f}: {type(w).__name__}: must be an object")
            prev_t = None
            continue
        for key in w:
            if key not in _WP_KEYS:
                out.append(f"{f}.{key!s}: unknown field: allowed are {', '.join(_WP_KEYS)}")
        for key, lim in (("t_s", MAX_TIME_S), ("x_mm", MAX_COORD_MM), ("y_mm", MAX_COORD_MM),
                         ("theta_deg", MAX_THETA_DEG)):
            v = w.get(key)
            if not _is_num(v):
                out.append(f"{f}.{key}: {v!r}: must be a finite number")
            elif abs(v) > lim or (key == "t_s" and v < 0):
                lo = 0 if key == "t_s" else -lim
                out.append(f"{f}.{key}: {v!r}: must lie in [{lo:g}, {lim:g}]")
        t = w.get("t_s")
        if _is_num(t):
            if prev_t is not None and not t > prev_t:
                out.append(f"{f}.t_s: {t!r}: must be greater than the previous waypoint's "
                           f"{prev_t!r} (times increase)")
            prev_t = float(t)
        gait = w.get("gait")
        p = w.get("param")
        if gait not in PARAM_LIMITS:
            out.append(f"{f}.gait: {gait!r}: must be 'RL' or 'TiP'")
            if not _is_num(p):
                out.append(f"{f}.param: {p!r}: must be a finite number")
        else:
            lo, hi, unit = PARAM_LIMITS[gait]
            if not _is_num(p):
                out.append(f"{f}.param: {p!r}: must be a finite number")
            elif not lo <= p <= hi:
                out.append(f"{f}.param: {p!r}: must lie in [{lo:g}, {hi:g}] {unit} for {gait}")
    return out


def decode_plan(data: Any) -> Plan:
    """Check and build a plan from JSON text (str/bytes) or a parsed mapping.

    Raises:
        PlanValidationError: listing every problem found.
    """
    if isinstance(data, str | bytes | bytearray):
        if len(data) > MAX_TEXT_BYTES:
            raise PlanValidationError([f"plan: {len(data)} bytes: must be at most "
                                       f"{MAX_TEXT_BYTES}"])
        try:
            data = json.loads(data, parse_constant=lambda c: float(c))
        except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
            raise PlanValidationError([f"plan: not valid JSON ({exc})"]) from None
    reasons = validate_plan_mapping(data)
    if reasons:
        raise PlanValidationError(reasons)
    wps = tuple(Waypoint(float(w["t_s"]), float(w["x_mm"]), float(w["y_mm"]),
                         float(w["theta_deg"]), w["gait"], float(w["param"]))
                for w in data["waypoints"])
    return Plan(data["robot"], data["created"], data["map"], wps, data["version"])
