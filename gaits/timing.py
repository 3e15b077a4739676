"""Gait timing from the robot's joint limits: as fast as the servos allow, never faster
than the paper.

A chain variant's fitted joint angles depend only on its parameter and its phase φ = t/T in
the cycle (the contact schedule, the amplitude profile and the travelling wave are all
written in the phase), so the period only scales time: with ``q(φ)`` the fitted joints,

    q̇ = q′/T,   q̈ = q″/T²,   q⃛ = q‴/T³      (′ = d/dφ, rad per cycle^k).

The fastest period that keeps every joint within ``fraction`` of its velocity, acceleration
and jerk limits over the gait's whole parameter range is then

    T = max(T_paper, max_j q′_j/(c·v_j), max_j √(q″_j/(c·a_j)), max_j ∛(q‴_j/(c·j_j)))

(the limit-bound part rounded up to a whole number of control periods)
with the peaks taken over the range (Turn-in-Place |Ā| ≤ 120 mm, Rectilinear |κ| ≤
1.5e−3 1/mm; their mirror images p → −p mirror the yaw joints and leave every peak as it is,
tests/gaits/test_chain_fit.py, so the grid covers p ≥ 0). ``T_paper`` is the paper's timing
(Turn-in-Place T = 5 s, Rectilinear |f| = 0.4 Hz): the gaits and their maps are the paper's
at that timing, and nothing here runs them faster.

The phase derivatives are those of a periodic quintic spline through the fits at
:data:`PHASES` phases per cycle — the resolution of the joint tables the engine runs
(:mod:`gaits.table`), so these are the rates of the targets the smoother is handed. (A
Rectilinear hump meets the ground with a jump of curvature: its fitted joints' second and
third phase derivatives grow as the phase grid is refined, so the figures are stated at
this resolution; what the drives get is the smoother's jerk-limited command, checked
within the limits by the tests.)

``fraction`` (:data:`LIMIT_FRACTION`, 0.8) leaves room under the smoother's own share
(0.85, :class:`firmware_host.smoother.JointSmoother`) for the blends between gaits and
parameters and for tracking corrections. Pure: numpy/scipy, a few hundred joint fits,
about two seconds per gait, once per process and robot (cached) — or none, where a joint
table stored with it is loaded (:mod:`gaits.table_store` keeps the timing the table was
built at beside it: :func:`remember_timing`).
"""

from __future__ import annotations

import dataclasses
import json
import math
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.interpolate import make_interp_spline

from gaits.fit import fit_cycle
from gaits.registry import GaitSpec, get_gait
from gaits.robot import Robot

#: share of each joint limit the gait's own targets may use
LIMIT_FRACTION = 0.8
#: phases per cycle at which the fits are taken (the joint tables' resolution)
PHASES = 100
#: parameter values (from 0 to the limit) the peaks are taken over
PARAM_POINTS = 5
_EVAL = 2000  # evaluation points per cycle on the spline
_ORDERS = ("velocity", "acceleration", "jerk")


@dataclass(frozen=True)
class GaitTiming:
    """The period chosen for a gait on a robot, and the joints' peaks at it.

    ``peak_*`` are the largest magnitudes over every joint, phase and parameter value at
    ``period_s``; ``limit_*`` the joint limits (the smallest, where joints differ);
    ``binding`` says what set the period: ``"paper"`` (the paper's timing fits), or the
    ``"velocity"``, ``"acceleration"`` or ``"jerk"`` limit.
    """

    gait: str
    period_s: float
    paper_period_s: float
    fraction: float
    binding: str
    peak_velocity_rad_s: float
    peak_acceleration_rad_s2: float
    peak_jerk_rad_s3: float
    limit_velocity_rad_s: float
    limit_acceleration_rad_s2: float
    limit_jerk_rad_s3: float
    #: per order, the parameter value where the peak (relative to its limit) is
    worst_param: tuple[float, float, float]

    @property
    def frequency_hz(self) -> float:
        return 1.0 / self.period_s

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready, unit-suffixed (``snakectl gait --json``'s ``timing``)."""
        return {
            "period_s": self.period_s,
            "frequency_hz": self.frequency_hz,
            "paper_period_s": self.paper_period_s,
            "limit_fraction": self.fraction,
            "binding": self.binding,
            "peak_velocity_rad_s": self.peak_velocity_rad_s,
            "peak_acceleration_rad_s2": self.peak_acceleration_rad_s2,
            "peak_jerk_rad_s3": self.peak_jerk_rad_s3,
            "limit_velocity_rad_s": self.limit_velocity_rad_s,
            "limit_acceleration_rad_s2": self.limit_acceleration_rad_s2,
            "limit_jerk_rad_s3": self.limit_jerk_rad_s3,
            "velocity_ratio": self.peak_velocity_rad_s / self.limit_velocity_rad_s,
            "acceleration_ratio": self.peak_acceleration_rad_s2 / self.limit_acceleration_rad_s2,
            "jerk_ratio": self.peak_jerk_rad_s3 / self.limit_jerk_rad_s3,
        }


def timing_to_json(timing: GaitTiming) -> str:
    """Every field of ``timing``, exactly (floats by repr): what a stored table keeps."""
    return json.dumps(dataclasses.asdict(timing), sort_keys=True)


def timing_from_json(text: str) -> GaitTiming:
    """The :class:`GaitTiming` of :func:`timing_to_json`.

    Raises:
        ValueError: not JSON, or not a timing's fields with their types.
    """
    doc = json.loads(text)
    names = [f.name for f in dataclasses.fields(GaitTiming)]
    if not isinstance(doc, dict) or sorted(doc) != sorted(names):
        raise ValueError(f"a gait timing has the fields {names}")
    worst = doc["worst_param"]
    floats = [doc[n] for n in names if n not in ("gait", "binding", "worst_param")]
    if not (isinstance(doc["gait"], str) and isinstance(doc["binding"], str)
            and isinstance(worst, list) and len(worst) == 3
            and all(isinstance(v, int | float) and not isinstance(v, bool)
                    and math.isfinite(v) for v in (*floats, *worst))):
        raise ValueError("a gait timing's values: gait and binding text, the others finite "
                         "numbers, worst_param three")
    return GaitTiming(**{**doc, "worst_param": (worst[0], worst[1], worst[2])})


def phase_peaks(spec: GaitSpec, params: Any, robot: Robot, phases: int = PHASES) -> np.ndarray:
    """Largest |dᵏq/dφᵏ| of each joint over one cycle, k = 1, 2, 3: shape (3, n_joints),
    rad per cycle^k. ``params`` may have any period (the fit is taken at phases)."""
    q, _ = fit_cycle(spec, params, robot, phases)
    ph = np.arange(phases + 1) / phases
    s = make_interp_spline(ph, np.vstack([q, q[:1]]), k=5, bc_type="periodic", axis=0)
    x = np.arange(_EVAL) / _EVAL
    return np.stack([np.abs(s(x, k)).max(axis=0) for k in (1, 2, 3)])


def period_for(peaks: np.ndarray, robot: Robot, fraction: float
               ) -> tuple[float, np.ndarray]:
    """The shortest period keeping ``peaks`` (3, n) within ``fraction`` of the limits, and
    that period's need per order (velocity, acceleration, jerk), s."""
    lim = np.stack([robot.velocity_limits_rad_s, robot.acceleration_limits_rad_s2,
                    robot.jerk_limits_rad_s3]) * fraction
    need = np.array([float((peaks[k] / lim[k]).max()) ** (1.0 / (k + 1)) for k in range(3)])
    return float(need.max()), need


def derive_timing(spec: GaitSpec, shape: Any, robot: Robot, paper_period_s: float,
                  fraction: float = LIMIT_FRACTION, points: int = PARAM_POINTS,
                  phases: int = PHASES) -> GaitTiming:
    """The period of ``spec`` (a :class:`~gaits.registry.GaitSpec`) for ``robot``.

    ``shape(value, robot)`` gives the chain variant's parameters at ``value`` (any period);
    the peaks are taken at ``points`` values from 0 to ``spec.limit``.
    """
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"limit fraction {fraction} must be in (0, 1]")
    values = np.linspace(0.0, spec.limit, points)
    per_value = [phase_peaks(spec, shape(float(v), robot), robot, phases) for v in values]
    peaks = np.max(per_value, axis=0)  # (3, n)
    t_need, need = period_for(peaks, robot, fraction)
    # a whole number of control periods: one cycle is then the same targets every time
    ticks = math.ceil(t_need * robot.control_rate_hz - 1e-9)
    period = max(paper_period_s, ticks / robot.control_rate_hz)
    binding = "paper" if paper_period_s >= t_need else _ORDERS[int(np.argmax(need))]
    lim = (float(robot.velocity_limits_rad_s.min()), float(robot.acceleration_limits_rad_s2.min()),
           float(robot.jerk_limits_rad_s3.min()))
    lims = np.stack([robot.velocity_limits_rad_s, robot.acceleration_limits_rad_s2,
                     robot.jerk_limits_rad_s3])
    w = [float(values[int(np.argmax([float((pv[k] / lims[k]).max()) for pv in per_value]))])
         for k in range(3)]
    at = [float(peaks[k].max()) / period ** (k + 1) for k in range(3)]
    return GaitTiming(spec.name, period, paper_period_s, fraction, binding, at[0], at[1], at[2],
                      *lim, (w[0], w[1], w[2]))


#: the timings this process knows, by (gait, robot, fraction)
_TIMINGS: dict[tuple[str, Robot, float], GaitTiming] = {}
_TIMINGS_LOCK = threading.Lock()
#: (gait, id of a description object, fraction) → that object, the table of timings it was
#: found in and the timing: a timing once known is never replaced in its table
_RECENT: dict[tuple[str, int, float], tuple[Robot, dict[tuple[str, Robot, float], GaitTiming],
                                             GaitTiming]] = {}


def _timing_key(gait: str, robot: Robot, fraction: float) -> tuple[str, Robot, float]:
    """What a gait's timing depends on: the robot's description but its name."""
    return gait, robot.unnamed(), fraction


def chain_timing(gait: str, robot: Robot, fraction: float = LIMIT_FRACTION) -> GaitTiming:
    """The timing the robot runs ``gait``'s chain variant at: derived once per process
    (:func:`derive_timing`), unless a stored table brought it (:func:`remember_timing`)."""
    # the timing last found for this very description object: its key (a description
    # made anew under no name, hashed whole) costs more than the rest of a call
    recent = _RECENT.get((gait, id(robot), fraction))
    if recent is not None and recent[0] is robot and recent[1] is _TIMINGS:
        return recent[2]
    key = _timing_key(gait, robot, fraction)
    with _TIMINGS_LOCK:
        known = _TIMINGS.get(key)
    if known is None:
        spec = get_gait(gait)
        derived = derive_timing(spec, spec.make_shape, robot, spec.paper_period_s, fraction)
        with _TIMINGS_LOCK:
            known = _TIMINGS.setdefault(key, derived)
    if len(_RECENT) >= 256:
        _RECENT.clear()
    _RECENT[(gait, id(robot), fraction)] = (robot, _TIMINGS, known)
    return known


def remember_timing(timing: GaitTiming, robot: Robot) -> None:
    """Take ``timing`` as :func:`chain_timing` of its gait, ``robot`` and fraction in this
    process: the timing a stored joint table was built at, derived by this same code from
    the same inputs (the table's key holds them all, :func:`gaits.table_store.table_key`).
    A timing already known is kept."""
    with _TIMINGS_LOCK:
        _TIMINGS.setdefault(_timing_key(timing.gait, robot, timing.fraction), timing)


def chain_params(spec: GaitSpec, value: float, robot: Robot) -> Any:
    """The parameters the robot runs ``spec`` with at ``value``: its chain variant
    (:meth:`~gaits.registry.GaitSpec.make_shape`) at the period of :func:`chain_timing`.

    Raises:
        GaitParameterError: ``value`` outside the gait's limits.
    """
    return spec.with_period(spec.make_shape(value, robot), chain_timing(spec.name, robot).period_s)
