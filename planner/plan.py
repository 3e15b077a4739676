"""The plan type and its JSON codec (schema ``snakectl.plan/1``).

A plan is what the planner sends and the daemon stores::

    {"version": "snakectl.plan/1", "robot": "snake1", "created": "2026-01-01T00:00:00+00:00",
     "map": "rooms",
     "waypoints": [{"t_s": 0.0, "x_mm": 0.0, "y_mm": 0.0, "theta_deg": 90.0,
                    "gait": "rectilinear", "param": 0.0}, ...]}

``gait`` is a :class:`gaits.registry.Gait` name; ``param`` is κ in 1/mm for
``rectilinear``, Ā in mm for ``tip`` and the amplitude a in rad for the turning gaits
(``omega``, ``cmu-turn``, ``conical-sidewinding``, ``frequency-turning``). (The first
plans named the gaits ``RL`` and ``TiP``, the paper's labels: those are still read, with a
:class:`DeprecationWarning` naming the gait's name, and never written.) Waypoint i's gait
and parameter are the command that brings the robot from waypoint i−1 to waypoint i by
``t_s``; waypoint 0 is the start pose (its command is never run). θ is unwrapped (it may
pass ±180°).

A waypoint of ``gait`` ``hold`` (``param`` 0) is a wait: the robot stays where the previous
waypoint put it until the hold's ``t_s`` (its pose is the previous waypoint's: a hold may
move no more than :attr:`PlanLimits.slack_mm` and ``slack_deg``). The daemon's tracker
holds the joints through it and its plan clock runs on (the fleet's schedule inserts one
where a plan must wait for another robot: :mod:`planner.schedule`). A daemon older than
the hold refuses a plan holding one, naming the waypoint's gait.

:func:`decode_plan` checks everything and, on any problem, raises
:class:`~planner.errors.PlanValidationError` listing every problem as a
:class:`~gaits.errors.Problem` (field, value, rule). Nothing half-valid is returned. The text
is read by :func:`gaits.strict_json.parse`: its size is checked before anything is parsed
(``max_bytes``), then its nesting depth, duplicate keys are refused; ``max_waypoints`` caps
the waypoints. With :class:`PlanLimits` (built from the control-to-action maps) a plan whose
consecutive waypoints ask for more speed or turn rate than the gaits give (with a margin)
is refused, naming the waypoint, and so is a waypoint whose gait has no map there (the
turning gaits, until their maps are regressed: the daemon could not track it).

Defaults: the longest plan of the three scenarios (rooms, ~2,000 s) has a few hundred
waypoints and ~60 kB of JSON; the caps (:data:`DEFAULT_MAX_BYTES` 2 MB,
:data:`DEFAULT_MAX_WAYPOINTS` 20,000) leave a margin of ~30× for longer missions and stay
small enough to decode in tens of milliseconds.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from itertools import pairwise
from typing import Any, TypeGuard, overload

import numpy as np

from gaits.errors import Problem
from gaits.maps import GaitMaps
from gaits.names import GAITS, MAPPED_GAITS, Gait
from gaits.registry import SPECS
from gaits.strict_json import parse
from planner.errors import PlanValidationError

PLAN_VERSION = "snakectl.plan/1"
#: the hard ceiling of the schema (a configuration may set a lower cap, never a higher one)
MAX_WAYPOINTS = 100_000
MAX_TEXT_BYTES = 16_000_000
#: the caps a daemon applies unless configured otherwise (see the module doc)
DEFAULT_MAX_BYTES = 2_000_000
DEFAULT_MAX_WAYPOINTS = 20_000
#: arrays and objects nest 3 deep in a plan; anything deeper is not a plan
MAX_DEPTH = 8
#: problems listed at most (a plan with every waypoint wrong says so in one more line)
MAX_PROBLEMS = 200
MAX_COORD_MM = 1.0e7
MAX_THETA_DEG = 1.0e6
MAX_TIME_S = 1.0e7
#: gait → (parameter limits, unit)
PARAM_LIMITS: dict[Gait, tuple[float, float, str]] = {
    **{g: (-s.limit, s.limit, s.unit) for g, s in SPECS.items()}, Gait.HOLD: (0.0, 0.0, "")}
#: a plan step's code in a :class:`WaypointTable`: the gait's index in GAITS, the hold -1
_HOLD_CODE = -1.0
#: the spellings of the first plans (the paper's labels, the registry's display names of
#: the two gaits those plans knew), read with a DeprecationWarning
DEPRECATED_GAIT_NAMES: dict[str, Gait] = {SPECS[g].display_name: g for g in MAPPED_GAITS}
_WP_KEYS = ("t_s", "x_mm", "y_mm", "theta_deg", "gait", "param")
_TOP_KEYS = ("version", "robot", "created", "map", "waypoints")


@dataclass(frozen=True, slots=True)
class Waypoint:
    t_s: float
    x_mm: float
    y_mm: float
    theta_deg: float
    gait: Gait
    param: float


class WaypointTable(Sequence[Waypoint]):
    """The waypoints of a plan as one float array (t_s, x_mm, y_mm, theta_deg, param,
    gait code: the gait's index in :data:`gaits.registry.GAITS`), read back one
    :class:`Waypoint` at a time. A long plan
    crosses a process boundary as one buffer, and nothing builds 20,000 objects at once
    where a control loop shares the interpreter (the tracker only indexes)."""

    __slots__ = ("_a",)

    def __init__(self, array: np.ndarray) -> None:
        a = np.asarray(array, dtype=float)
        if a.ndim != 2 or a.shape[1] != 6:
            raise ValueError(f"waypoint array of shape {a.shape}: must be (N, 6)")
        self._a = a

    @classmethod
    def of(cls, waypoints: Sequence[Waypoint]) -> WaypointTable:
        return cls(np.array([(w.t_s, w.x_mm, w.y_mm, w.theta_deg, w.param,
                              _HOLD_CODE if w.gait == Gait.HOLD else float(GAITS.index(w.gait)))
                             for w in waypoints], dtype=float
                            ).reshape(-1, 6))

    @property
    def array(self) -> np.ndarray:
        return self._a

    def __len__(self) -> int:
        return int(self._a.shape[0])

    @overload
    def __getitem__(self, i: int) -> Waypoint: ...

    @overload
    def __getitem__(self, i: slice) -> list[Waypoint]: ...

    def __getitem__(self, i: int | slice) -> Waypoint | list[Waypoint]:
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        t, x, y, th, p, g = self._a[i].tolist()
        return Waypoint(t, x, y, th, Gait.HOLD if g < 0 else GAITS[int(g)], p)


@dataclass(frozen=True)
class Plan:
    """A checked multi-gait plan. Build one with :func:`decode_plan` or the planner."""

    robot: str
    created: str
    map: str
    waypoints: Sequence[Waypoint]  # a tuple, or a WaypointTable (the daemon's plans)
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


def _is_num(v: object) -> TypeGuard[float]:
    """A finite number (an integer of any size counts: the range checks refuse a huge one)."""
    if isinstance(v, bool):
        return False
    return isinstance(v, int) or (isinstance(v, float) and math.isfinite(v))


@dataclass(frozen=True)
class PlanLimits:
    """What the gaits can do, with a margin: a plan asking more between two waypoints is
    refused. ``speed_mm_s`` and ``turn_deg_s`` are the fastest the maps give (any gait,
    any parameter), times ``1 + margin``; ``by_gait`` holds the same per gait (gait,
    speed, turn rate), and a step is held to its own gait's where it is listed (a
    Turn-in-Place step crawling at the Rectilinear gait's speed is refused);
    ``slack_mm`` and ``slack_deg`` are allowed on every step on top (rounding, pose noise
    in a replanned start). ``gaits`` are the gaits the maps hold: a waypoint of any other
    gait is refused.

    Built from the maps the daemon tracks with (:meth:`from_maps`): the planner plans
    with the same maps and never asks more than they give at a step's own parameter
    (:mod:`planner.refine`), so its plans pass. The margin (0.25) is what a plan may ask
    beyond the maps before it is refused; the tracker closes the rest on the pose. It was
    0.5 until the planner's own plans stopped asking up to 1.22 × the maps.
    """

    speed_mm_s: float
    turn_deg_s: float
    margin: float = 0.25
    slack_mm: float = 50.0
    slack_deg: float = 5.0
    gaits: tuple[Gait, ...] = MAPPED_GAITS
    by_gait: tuple[tuple[Gait, float, float], ...] = ()

    @classmethod
    def from_maps(cls, maps: GaitMaps, margin: float = 0.25) -> PlanLimits:
        per = []
        for m in map(maps.for_gait, maps.gaits):
            p = np.linspace(m.param_min, m.param_max, 201)
            x, y, om = m.evaluate(p)
            per.append((m.gait, float(np.max(np.hypot(x, y))) * (1.0 + margin),
                        float(np.max(np.abs(om))) * (1.0 + margin)))
        return cls(max(v for _, v, _ in per), max(w for _, _, w in per), margin,
                   gaits=maps.gaits, by_gait=tuple(per))

    def caps(self, gait: Gait) -> tuple[float, float]:
        """(speed mm/s, turn rate deg/s) a step of ``gait`` may ask, with the margin (a
        hold: none, only the slack)."""
        if gait == Gait.HOLD:
            return 0.0, 0.0
        for g, v, w in self.by_gait:
            if g == gait:
                return v, w
        return self.speed_mm_s, self.turn_deg_s


def _add(out: list[Problem], field: str, value: object, problem: str) -> None:
    if len(out) < MAX_PROBLEMS:
        out.append(Problem(field, value, problem))
    elif len(out) == MAX_PROBLEMS:
        out.append(Problem("plan", None, f"more than {MAX_PROBLEMS} problems; the rest "
                                         "are not listed"))


def _check_str(data: Mapping[str, Any], key: str, limit: int, out: list[Problem]) -> None:
    v = data.get(key)
    if not isinstance(v, str) or not v:
        _add(out, key, v, "must be a non-empty string")
    elif len(v) > limit:
        _add(out, key, v, f"{len(v)} characters: must be at most {limit}")


def _check_header(data: Mapping[str, Any], out: list[Problem]) -> None:
    for key in data:
        if key not in _TOP_KEYS:
            _add(out, str(key), data[key], f"unknown field: allowed are {', '.join(_TOP_KEYS)}")
    if data.get("version") != PLAN_VERSION:
        _add(out, "version", data.get("version"), f"must be {PLAN_VERSION!r}")
    _check_str(data, "robot", 64, out)
    _check_str(data, "map", 256, out)
    _check_str(data, "created", 64, out)
    created = data.get("created")
    if isinstance(created, str) and 0 < len(created) <= 64:
        try:
            datetime.fromisoformat(created)
        except ValueError:
            _add(out, "created", created, "must be an ISO 8601 date and time")


def _check_waypoint(i: int, w: Any, prev_t: float | None, out: list[Problem]) -> float | None:
    """Problems of waypoint ``i``; returns its time when it is a number (for the next)."""
    f = f"waypoints[{i}]"
    if not isinstance(w, Mapping):
        _add(out, f, w, "must be an object")
        return None
    for key in w:
        if key not in _WP_KEYS:
            _add(out, f"{f}.{key!s}", w[key], f"unknown field: allowed are {', '.join(_WP_KEYS)}")
    for key, lim in (("t_s", MAX_TIME_S), ("x_mm", MAX_COORD_MM), ("y_mm", MAX_COORD_MM),
                     ("theta_deg", MAX_THETA_DEG)):
        v = w.get(key)
        if not _is_num(v):
            _add(out, f"{f}.{key}", v, "must be a finite number")
        elif abs(v) > lim or (key == "t_s" and v < 0):
            _add(out, f"{f}.{key}", v, f"must lie in [{0 if key == 't_s' else -lim:g}, {lim:g}]")
    gait, p = w.get("gait"), w.get("param")
    if isinstance(gait, str) and gait in DEPRECATED_GAIT_NAMES:
        gait = DEPRECATED_GAIT_NAMES[gait]
    if not isinstance(gait, str) or gait not in PARAM_LIMITS:
        _add(out, f"{f}.gait", gait, "must be one of " + ", ".join(map(repr, PARAM_LIMITS)))
        if not _is_num(p):
            _add(out, f"{f}.param", p, "must be a finite number")
    else:
        lo, hi, unit = PARAM_LIMITS[Gait(gait)]
        if not _is_num(p):
            _add(out, f"{f}.param", p, "must be a finite number")
        elif not lo <= p <= hi:
            _add(out, f"{f}.param", p, f"must lie in [{lo:g}, {hi:g}] {unit} for {gait}")
    t = w.get("t_s")
    if not _is_num(t):
        return None
    if prev_t is not None and not t > prev_t:
        _add(out, f"{f}.t_s", t, f"must be greater than the previous waypoint's {prev_t!r} "
                                 "(times increase)")
    try:
        return float(t)
    except OverflowError:  # an integer past the float range: nothing to compare with
        return None


def validate_plan_mapping(data: Any, max_waypoints: int = MAX_WAYPOINTS) -> list[Problem]:
    """Every problem of a parsed plan (up to :data:`MAX_PROBLEMS`); empty when valid."""
    out: list[Problem] = []
    if not isinstance(data, Mapping):
        return [Problem("plan", type(data).__name__, "must be a JSON object")]
    _check_header(data, out)
    wps = data.get("waypoints")
    if not isinstance(wps, list):
        _add(out, "waypoints", type(wps).__name__ if wps is not None else None,
             "must be a list")
        return out
    cap = min(max_waypoints, MAX_WAYPOINTS)
    if not 1 <= len(wps) <= cap:
        _add(out, "waypoints", f"{len(wps)} waypoints", f"must hold 1..{cap}")
        if len(wps) > cap:
            return out
    prev_t: float | None = None
    for i, w in enumerate(wps):
        prev_t = _check_waypoint(i, w, prev_t, out)
    return out


def check_feasible(plan: Plan, limits: PlanLimits) -> list[Problem]:
    """Steps between consecutive waypoints that ask more than the gaits can do, and
    waypoints of gaits the limits' maps do not hold (waypoint 0's gait is never run)."""
    out: list[Problem] = []
    w = plan.waypoints
    for i in range(1, len(w)):
        if w[i].gait not in limits.gaits and w[i].gait != Gait.HOLD:
            _add(out, f"waypoints[{i}].gait", str(w[i].gait),
                 "has no control-to-action map here, so it cannot be tracked; the maps "
                 "hold " + ", ".join(map(str, limits.gaits)))
    for i in range(1, len(w)):
        a, b = w[i - 1], w[i]
        dt = b.t_s - a.t_s
        d = math.hypot(b.x_mm - a.x_mm, b.y_mm - a.y_mm)
        turn = abs(b.theta_deg - a.theta_deg)
        v_cap, w_cap = limits.caps(b.gait)
        gives = f"the maps give {b.gait}" if limits.by_gait else "the gaits make"
        turns = f"the maps give {b.gait}" if limits.by_gait else "the gaits turn"
        if b.gait == Gait.HOLD:
            gives = turns = "a hold stays at the previous waypoint's pose:"
        if d > v_cap * dt + limits.slack_mm:
            _add(out, f"waypoints[{i}]", f"{d:.1f} mm in {dt:g} s",
                 f"asks {d / dt:.4g} mm/s from waypoint {i - 1}: {gives} at most "
                 f"{v_cap:.3g} mm/s (with margin) + {limits.slack_mm:g} mm a step")
        if turn > w_cap * dt + limits.slack_deg:
            _add(out, f"waypoints[{i}]", f"{turn:.1f} deg in {dt:g} s",
                 f"asks {turn / dt:.4g} deg/s from waypoint {i - 1}: {turns} at most "
                 f"{w_cap:.3g} deg/s (with margin) + {limits.slack_deg:g} deg a step")
    return out


def _gait(name: str) -> Gait:
    return DEPRECATED_GAIT_NAMES.get(name) or Gait(name)


def _warn_deprecated(names: set[str]) -> None:
    for old in sorted(names & DEPRECATED_GAIT_NAMES.keys()):
        warnings.warn(f"plan gait {old!r} is deprecated: write "
                      f"{str(DEPRECATED_GAIT_NAMES[old])!r}", DeprecationWarning, stacklevel=3)


def decode_plan(data: Any, *, max_bytes: int = MAX_TEXT_BYTES,
                max_waypoints: int = MAX_WAYPOINTS, limits: PlanLimits | None = None,
                robot: str | None = None) -> Plan:
    """Check and build a plan from JSON text (str/bytes) or a parsed mapping.

    ``robot``: the plan must name this robot. ``limits``: refuse steps the gaits cannot
    make (:func:`check_feasible`).

    Raises:
        PlanValidationError: listing every problem found (never another exception for
            bad input).
    """
    if isinstance(data, str | bytes | bytearray | memoryview):
        data, problems = parse(data, max_bytes=min(max_bytes, MAX_TEXT_BYTES),
                               max_depth=MAX_DEPTH)
        if problems:
            raise PlanValidationError([Problem("plan", p.value, p.problem) for p in problems])
    problems = validate_plan_mapping(data, max_waypoints)
    if robot is not None and not problems and data["robot"] != robot:
        problems.append(Problem("robot", data["robot"], f"this robot is {robot!r}"))
    if problems:
        raise PlanValidationError(problems)
    wps = tuple(Waypoint(float(w["t_s"]), float(w["x_mm"]), float(w["y_mm"]),
                         float(w["theta_deg"]), _gait(w["gait"]), float(w["param"]))
                for w in data["waypoints"])
    _warn_deprecated({w["gait"] for w in data["waypoints"]})
    plan = Plan(data["robot"], data["created"], data["map"], wps, data["version"])
    if limits is not None:
        problems = check_feasible(plan, limits)
        if problems:
            raise PlanValidationError(problems)
    return plan
