"""Control-to-action maps: gait parameter → time-averaged body velocity ξ = (x, y, ω).

One :class:`ControlToActionMap` per gait, as the paper's Φ^TiP(Ā) and Φ^RL(κ): the sampled
points a sweep measured, and per component a least-squares polynomial in the parameter with
the parity the mirror symmetry demands (x even, y odd, ω odd — linear by default). The
planner uses :meth:`~ControlToActionMap.evaluate`, :meth:`~ControlToActionMap.omega_range`
and the saturated inverse :meth:`~ControlToActionMap.inverse_omega`.

Units: x and y in mm/s, ω in deg/s; Ā in mm, κ in 1/mm. Pure: numpy only, no file I/O —
:meth:`ControlToActionMap.from_mapping` takes the parsed JSON, :meth:`to_mapping` gives it
back. Schema ``snakectl.control_to_action_map/1``; a set of both gaits is
``snakectl.control_to_action_maps/1`` (:class:`GaitMaps`).

Errors: :class:`ControlToActionMapError` (a :class:`~gaits.errors.ConfigError`) naming the
field, the value and the rule.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, TypeGuard

import numpy as np
import numpy.typing as npt
from numpy.polynomial import polynomial as P

from gaits.arrays import FloatArray
from gaits.errors import ConfigError
from gaits.names import GAITS, MAPPED_GAITS, TURNING_GAITS, Gait
from gaits.registry import SPECS, get_gait

SCHEMA = "snakectl.control_to_action_map/1"
SET_SCHEMA = "snakectl.control_to_action_maps/1"
COMPONENTS = ("x", "y", "omega")

#: gait → (parameter name, lower limit, upper limit) — the gaits' saturation limits
PARAMETERS: dict[Gait, tuple[str, float, float]] = {
    g: (s.parameter, -s.limit, s.limit) for g, s in SPECS.items()}
#: parity of each component's polynomial (mirror symmetry: p → −p mirrors the motion)
PARITY = {"x": "even", "y": "odd", "omega": "odd"}
DEFAULT_DEGREES = {"x": 2, "y": 1, "omega": 1}
#: the turning gaits a map set may hold beyond Turn-in-Place
OTHER_TURNING_GAITS: tuple[Gait, ...] = tuple(g for g in TURNING_GAITS if g not in MAPPED_GAITS)
_MAX_POINTS = 10_000
_MAX_DEGREE = 9


class ControlToActionMapError(ConfigError):
    """A map breaks a rule (bad field, non-monotone ω where an inverse is needed, …)."""


def _err(key: str, value: object, rule: str, source: str | None) -> ControlToActionMapError:
    return ControlToActionMapError(key, value, rule, source)


def _finite(x: object) -> TypeGuard[float]:
    """A finite int or float (not a bool)."""
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def fit_from_points(params: Sequence[float] | FloatArray, xi: npt.ArrayLike,
                    degrees: Mapping[str, int] | None = None) -> dict[str, list[float]]:
    """Least-squares fit of each ξ component with the parity of :data:`PARITY`.

    ``xi`` is (n, 3): x mm/s, y mm/s, ω deg/s per parameter value. Returns coefficients,
    lowest power first, with zeros at the powers the parity excludes.
    """
    p = np.asarray(params, dtype=float)
    xi = np.asarray(xi, dtype=float).reshape(len(p), 3)
    deg = {**DEFAULT_DEGREES, **(degrees or {})}
    # scale the parameter so the design matrix is well conditioned (κ is ~1e−3)
    scale = float(np.max(np.abs(p))) or 1.0
    out: dict[str, list[float]] = {}
    for col, comp in enumerate(COMPONENTS):
        start = 0 if PARITY[comp] == "even" else 1
        powers = list(range(start, deg[comp] + 1, 2))
        if not powers:
            raise ValueError(f"degree {deg[comp]} leaves no {PARITY[comp]} power for {comp}")
        a = np.stack([(p / scale) ** k for k in powers], axis=1)
        c, *_ = np.linalg.lstsq(a, xi[:, col], rcond=None)
        coef = [0.0] * (max(powers) + 1)
        for k, ck in zip(powers, c, strict=True):
            coef[k] = float(ck / scale**k)
        out[comp] = coef
    return out


@dataclass(frozen=True)
class ControlToActionMap:
    """Φ for one gait: sampled points, parity-constrained polynomial fit, saturated inverse."""

    gait: Gait
    parameter: str
    param_min: float
    param_max: float
    points: tuple[tuple[float, float, float, float], ...]  # (param, x mm/s, y mm/s, ω deg/s)
    fit: Mapping[str, tuple[float, ...]]
    model: str
    model_parameters: Mapping[str, Any] = field(default_factory=dict)
    schema: str = SCHEMA

    # ------------------------------------------------------------------ building
    @classmethod
    def from_points(cls, gait: Gait, params: Sequence[float] | FloatArray, xi: npt.ArrayLike,
                    model: str,
                    model_parameters: Mapping[str, Any] | None = None,
                    degrees: Mapping[str, int] | None = None) -> ControlToActionMap:
        """Fit a map to sweep points (``xi`` rows: x mm/s, y mm/s, ω deg/s)."""
        name, lo, hi = PARAMETERS[gait]
        xi = np.asarray(xi, dtype=float).reshape(len(params), 3)
        fit = fit_from_points(params, xi, degrees)
        pts = tuple((float(p), float(row[0]), float(row[1]), float(row[2]))
                    for p, row in zip(params, xi, strict=True))
        return cls(gait, name, lo, hi, pts, {k: tuple(v) for k, v in fit.items()}, model,
                   dict(model_parameters or {}))

    @classmethod
    def from_mapping(cls, data: Any, source: str | None = None) -> ControlToActionMap:
        """Check and build a map from parsed JSON; every rule broken raises, naming the field."""
        if not isinstance(data, Mapping):
            raise _err("map", type(data).__name__, "must be a JSON object", source)
        if data.get("schema") != SCHEMA:
            raise _err("schema", data.get("schema"), f"must be {SCHEMA!r}", source)
        gait = data.get("gait")
        if not isinstance(gait, str) or gait not in PARAMETERS:
            raise _err("gait", gait, "must be one of " + ", ".join(map(repr, GAITS)), source)
        gait = Gait(gait)
        name, lo, hi = PARAMETERS[gait]
        par = data.get("parameter")
        if not isinstance(par, Mapping):
            raise _err("parameter", par, "must be an object with name, min, max", source)
        if par.get("name") != name:
            raise _err("parameter.name", par.get("name"), f"must be {name!r} for {gait}", source)
        pmin, pmax = par.get("min"), par.get("max")
        if not _finite(pmin):
            raise _err("parameter.min", pmin, "must be a finite number", source)
        if not _finite(pmax):
            raise _err("parameter.max", pmax, "must be a finite number", source)
        if not (lo <= pmin < pmax <= hi):
            raise _err("parameter", [pmin, pmax], f"need {lo:g} <= min < max <= {hi:g}", source)
        raw_pts = data.get("points")
        if not isinstance(raw_pts, list) or not 0 < len(raw_pts) <= _MAX_POINTS:
            raise _err("points", type(raw_pts).__name__,
                       f"must be a list of 1..{_MAX_POINTS} points", source)
        keys = ("param", "xi_x_mm_s", "xi_y_mm_s", "xi_omega_deg_s")
        pts: list[tuple[float, float, float, float]] = []
        for i, pt in enumerate(raw_pts):
            if not isinstance(pt, Mapping):
                raise _err(f"points[{i}]", pt, "must be an object", source)
            for k in keys:
                if not _finite(pt.get(k)):
                    raise _err(f"points[{i}].{k}", pt.get(k), "must be a finite number", source)
            p_, x_, y_, w_ = (float(pt[k]) for k in keys)
            pts.append((p_, x_, y_, w_))
        raw_fit = data.get("fit")
        if not isinstance(raw_fit, Mapping):
            raise _err("fit", raw_fit, "must be an object with x, y, omega", source)
        fit: dict[str, tuple[float, ...]] = {}
        for comp in COMPONENTS:
            c = raw_fit.get(comp)
            if (not isinstance(c, list) or not 0 < len(c) <= _MAX_DEGREE + 1
                    or not all(_finite(v) for v in c)):
                raise _err(f"fit.{comp}", c, f"must be 1..{_MAX_DEGREE + 1} finite "
                           "coefficients, lowest power first", source)
            fit[comp] = tuple(float(v) for v in c)
        inv = data.get("inverse", {"omega": {"kind": "monotone_fit"}})
        if not (isinstance(inv, Mapping) and isinstance(inv.get("omega"), Mapping)
                and inv["omega"].get("kind") == "monotone_fit"):
            raise _err("inverse.omega.kind", inv, "must be 'monotone_fit'", source)
        model = data.get("model")
        if not isinstance(model, str) or not model:
            raise _err("model", model, "must be a non-empty string", source)
        mp = data.get("model_parameters", {})
        if not isinstance(mp, Mapping):
            raise _err("model_parameters", mp, "must be an object", source)
        return cls(gait, name, float(pmin), float(pmax), tuple(pts), fit, model, dict(mp))

    def to_mapping(self) -> dict[str, Any]:
        """The JSON-ready mapping :meth:`from_mapping` reads back."""
        return {
            "schema": self.schema,
            "gait": str(self.gait),
            "parameter": {"name": self.parameter, "min": self.param_min, "max": self.param_max},
            "points": [{"param": p, "xi_x_mm_s": x, "xi_y_mm_s": y, "xi_omega_deg_s": w}
                       for p, x, y, w in self.points],
            "fit": {k: list(self.fit[k]) for k in COMPONENTS},
            "inverse": {"omega": {"kind": "monotone_fit"}},
            "model": self.model,
            "model_parameters": dict(self.model_parameters),
        }

    @property
    def period_s(self) -> float | None:
        """The gait period the map was measured at (``model_parameters``: ``period_s``, or
        ``frequency_hz`` as 1/|f|), s; None when the map does not say. A map holds only at
        its own timing: the planner times its plans by it."""
        mp = self.model_parameters
        t, f = mp.get("period_s"), mp.get("frequency_hz")
        if _finite(t) and t > 0:
            return float(t)
        if _finite(f) and f != 0:
            return 1.0 / abs(float(f))
        return None

    # ------------------------------------------------------------------ using
    def evaluate(self, param: float | np.ndarray) -> tuple[Any, Any, Any]:
        """ξ(param) from the fit: (x mm/s, y mm/s, ω deg/s); arrays broadcast."""
        x, y, w = (P.polyval(param, self.fit[c]) for c in COMPONENTS)
        return x, y, w

    def omega(self, param: float) -> float:
        """ω(param) in deg/s."""
        return float(P.polyval(param, self.fit["omega"]))

    @functools.cached_property
    def _omega_critical(self) -> FloatArray:
        """ω's turning points inside the range, found on first use and kept (the fit is
        frozen; the inverse needs them at 100 Hz)."""
        d = P.polyder(np.asarray(self.fit["omega"]))
        if len(d) == 0 or not np.any(d):
            return np.array([])
        r = P.polyroots(d) if len(d) > 1 else np.array([])
        r = r[np.abs(r.imag) < 1e-12].real
        return r[(r > self.param_min) & (r < self.param_max)]

    def omega_range(self) -> tuple[float, float]:
        """(min, max) of ω over [param_min, param_max], deg/s."""
        cand = np.concatenate([[self.param_min, self.param_max], self._omega_critical])
        w = P.polyval(cand, self.fit["omega"])
        return float(np.min(w)), float(np.max(w))

    def check_omega_monotone(self) -> None:
        """Raise unless ω is strictly monotone over the parameter range (needed for the inverse)."""
        crit = self._omega_critical
        w_lo, w_hi = self.omega(self.param_min), self.omega(self.param_max)
        if crit.size or w_lo == w_hi:
            raise ControlToActionMapError(
                f"{self.gait}.fit.omega", list(self.fit["omega"]),
                f"must be strictly monotone over [{self.param_min:g}, {self.param_max:g}] "
                f"{self.parameter} (turns at {crit.tolist()}) to be inverted")

    def inverse_omega(self, omega_deg_s: float) -> float:
        """The parameter whose ω is ``omega_deg_s``, saturated at the parameter limits.

        Raises:
            ControlToActionMapError: the ω fit is not monotone over the range, or ω is not finite.
        """
        if not math.isfinite(omega_deg_s):
            raise ControlToActionMapError("omega_deg_s", omega_deg_s, "must be finite")
        self.check_omega_monotone()
        lo, hi = self.param_min, self.param_max
        w_lo, w_hi = self.omega(lo), self.omega(hi)
        increasing = w_hi > w_lo
        below_lo = omega_deg_s <= w_lo if increasing else omega_deg_s >= w_lo
        above_hi = omega_deg_s >= w_hi if increasing else omega_deg_s <= w_hi
        if below_lo:
            return lo
        if above_hi:
            return hi
        c = np.asarray(self.fit["omega"], dtype=float)
        if len(c) == 2 or not np.any(c[2:]):
            return float(np.clip((omega_deg_s - c[0]) / c[1], lo, hi))
        # monotone: bisection on [lo, hi] to full double precision of the parameter
        a, b = lo, hi
        for _ in range(80):
            m = 0.5 * (a + b)
            if (self.omega(m) < omega_deg_s) == increasing:
                a = m
            else:
                b = m
        return 0.5 * (a + b)


@dataclass(frozen=True)
class GaitMaps:
    """The planner's maps: Φ^TiP and Φ^RL, and those of any other turning gait
    (:data:`gaits.names.TURNING_GAITS`) the set holds (``turning``, in the order of
    :data:`~gaits.names.GAITS`; a set without them plans as before)."""

    tip: ControlToActionMap
    rectilinear: ControlToActionMap
    turning: tuple[ControlToActionMap, ...] = ()

    @classmethod
    def from_mapping(cls, data: Any, source: str | None = None) -> GaitMaps:
        """Read ``{"schema": SET_SCHEMA, "tip": {...}, "rectilinear": {...}}`` and the
        optional maps of the other turning gaits under their names (``"omega": {...}``)."""
        if not isinstance(data, Mapping) or data.get("schema") != SET_SCHEMA:
            got = data.get("schema") if isinstance(data, Mapping) else type(data).__name__
            raise _err("schema", got, f"must be {SET_SCHEMA!r}", source)
        known = {"schema", *map(str, MAPPED_GAITS), *map(str, OTHER_TURNING_GAITS)}
        unknown = sorted(set(map(str, data)) - known)
        if unknown:
            raise _err(unknown[0], "…", "is not a gait with a map; known: "
                       + ", ".join(sorted(known - {"schema"})), source)
        tip = ControlToActionMap.from_mapping(data.get(Gait.TIP), source)
        rl = ControlToActionMap.from_mapping(data.get(Gait.RECTILINEAR), source)
        turning = tuple(ControlToActionMap.from_mapping(data[g], source)
                        for g in OTHER_TURNING_GAITS if g in data)
        return cls.of(tip, rl, source, turning)

    @classmethod
    def of(cls, tip: ControlToActionMap, rectilinear: ControlToActionMap,
           source: str | None = None, turning: Sequence[ControlToActionMap] = ()) -> GaitMaps:
        """Pair two maps (and any other turning gaits'), checking each is of its gait."""
        for m, want in ((tip, Gait.TIP), (rectilinear, Gait.RECTILINEAR)):
            if m.gait != want:
                raise _err(f"{want}.gait", m.gait, f"must be {str(want)!r}", source)
        by_gait = {m.gait: m for m in turning}
        for m in turning:
            if m.gait not in OTHER_TURNING_GAITS:
                raise _err(f"{m.gait}.gait", m.gait, "must be one of "
                           + ", ".join(map(str, OTHER_TURNING_GAITS)), source)
        if len(by_gait) != len(turning):
            raise _err("turning", [str(m.gait) for m in turning], "one map per gait", source)
        return cls(tip, rectilinear, tuple(by_gait[g] for g in OTHER_TURNING_GAITS
                                           if g in by_gait))

    def to_mapping(self) -> dict[str, Any]:
        return {"schema": SET_SCHEMA, str(Gait.TIP): self.tip.to_mapping(),
                str(Gait.RECTILINEAR): self.rectilinear.to_mapping(),
                **{str(m.gait): m.to_mapping() for m in self.turning}}

    @property
    def gaits(self) -> tuple[Gait, ...]:
        """The gaits these maps hold a map for: :data:`gaits.names.MAPPED_GAITS`, then the
        other turning gaits of the set."""
        return MAPPED_GAITS + tuple(m.gait for m in self.turning)

    def for_gait(self, gait: str) -> ControlToActionMap:
        """The map of a gait (:func:`gaits.registry.get_gait`'s names).

        Raises:
            UnknownGaitError: not a gait of the registry.
            ControlToActionMapError: a gait of the registry these maps hold no map for.
        """
        name = get_gait(gait).name
        if name is Gait.TIP:
            return self.tip
        if name is Gait.RECTILINEAR:
            return self.rectilinear
        for m in self.turning:
            if m.gait is name:
                return m
        raise _err("gait", str(name), "has no control-to-action map; maps are held for "
                   + ", ".join(map(str, self.gaits)), None)


def linear_maps(tip_x: float = 5.3, tip_omega_per_mm: float = 0.0382, rl_x: float = 36.0,
                rl_omega_per_inv_mm: float = -1696.7,
                model: str = "linear forms (tests and examples)") -> GaitMaps:
    """Maps of known linear forms: Φ^TiP = (tip_x, 0, k·Ā), Φ^RL = (rl_x, 0, k·κ)."""
    a = np.linspace(-120.0, 120.0, 13)
    k = np.linspace(-1.5e-3, 1.5e-3, 7)
    tip = ControlToActionMap.from_points(
        Gait.TIP, a, np.stack([np.full_like(a, tip_x), 0 * a, tip_omega_per_mm * a], 1), model,
        degrees={"x": 0})
    rl = ControlToActionMap.from_points(
        Gait.RECTILINEAR, k, np.stack([np.full_like(k, rl_x), 0 * k, rl_omega_per_inv_mm * k], 1),
        model, degrees={"x": 0})
    return GaitMaps(tip, rl)
