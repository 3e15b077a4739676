"""Pass 3: multi-gait refinement, as the paper states it, with |ω|
(docs/design.md#5-traversability-by-the-magnitude-of-the-turn-rate).

Stepping through the unicycle trajectory, point i is Rectilinear-traversable when
|ω^uni_i| ≤ 0.85·ω^RL_max (ω^RL_max = max_κ Φ^RL_ω(κ)); it then gets κ_i = (Φ^RL_ω)⁻¹(ω_i).
A maximal run of points that are not, from the last good point j to the run's last point k,
is replaced by: six Turn-in-Place cycles at g_j closing θ_{j→k} − θ_j at
ω^MG = Δθ·f^TiP/6, Rectilinear cycles with κ = 0 along the straight line g_j → g_k (their
number set by the speed Φ^RL_x(0)), and six Turn-in-Place cycles at g_k closing
θ_k − θ_{j→k}; Ā = (Φ^TiP_ω)⁻¹(ω^MG), saturated.

Where the paper is silent, and what this module does (each a named field of
:class:`RefineConfig`):

- ``tip_cycles`` is 6; when six cycles at the fastest Turn-in-Place rate cannot close the
  turn (|Δθ| > 6·ω^TiP_max/f^TiP), the block gets the fewest cycles that can, instead of
  a saturated Ā that would leave the heading short.
- ``min_turn_deg``: a turn smaller than this (default 1°) gets no Turn-in-Place block.
- ``final_turn_at_goal``: the goal is a position, so a run ending at the last point gets no
  closing turn there (default False).
- the number of Rectilinear cycles is the fewest whole cycles (at least one) at which the
  line asks no more than Φ^RL_x(0): rounding to the nearest would time a line of 1.49 cycles
  at 1.49 × the crawl's speed.
- ``retime_rl``: a Rectilinear point keeps the unicycle's arc (from the waypoint before it:
  length L = v^uni·T^intvl, turn Δθ = ω^uni·T^intvl, unless a block before it ended a little
  off the unicycle's point) but is timed at what the gait gives at its own κ: κ is the curvature
  the map turns at per mm, ω(κ)/|v(κ)| = Δθ/L (found by a fixed point from
  κ = (Φ^RL_ω)⁻¹(ω^uni·Φ^RL_x(0)/v^uni), the paper's κ = (Φ^RL_ω)⁻¹(ω^uni) when
  v^uni = Φ^RL_x(0)), and Δt = max(L/|v(κ)|, |Δθ|/|ω(κ)|). The crawl slows on a bend
  (the maps give less than Φ^RL_x(0) at κ ≠ 0): timed at Φ^RL_x(0) it would ask up to a
  sixth more than the gait makes; and the ε slack of pass 2 would leave the robot running
  ahead of, or behind, its own plan. With ``retime_rl`` off (the paper's literal timing)
  a step is timed at v^uni, which may ask up to ε more than the maps give.

Turning gaits (``turning``, a :class:`TurnChoice`): the paper's blocks turn with
Turn-in-Place; a robot with other turning gaits (:data:`gaits.names.TURNING_GAITS`, each
with its map) makes each turn with the one :meth:`TurnChoice.choose` picks at the turn's
spot: of the gaits whose swept circle (the radius of the smallest circle holding what the
body sweeps in a turn, ``docs/turning.md``) fits inside the free circle there, the
fastest; where none fits, the fastest of all. Turn-in-Place keeps the paper's six cycles
(``tip_cycles``); the others, whose maps are far from linear at small amplitudes (the
Omega Turn turns the other way below a = 0.2 rad), turn in the fewest whole cycles at up
to their saturated rate. The default, Turn-in-Place alone, is the paper's pass 3.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gaits.maps import ControlToActionMap, GaitMaps
from gaits.names import Gait
from gaits.rectilinear import PAPER_FREQUENCY_HZ
from gaits.tip import PAPER_PERIOD_S
from gaits.turning import SOURCE_PERIOD_S
from planner.errors import PlanningError
from planner.kinematic import step_pose
from planner.mpc import UnicycleTrajectory
from planner.plan import Waypoint

#: the radius of the smallest circle holding the region each turning gait sweeps in a 90°
#: turn at its best setting, mm: the MuJoCo world's, measured by ``snakectl compare turns``
#: (docs/turning.md, the mean of 3 seeds; the body's own half length is 400 mm)
SWEPT_RADIUS_MM: dict[Gait, float] = {
    Gait.TIP: 407.0, Gait.OMEGA: 516.0, Gait.CMU_TURN: 393.0,
    Gait.CONICAL_SIDEWINDING: 858.0, Gait.FREQUENCY_TURNING: 491.0}

#: (x mm, y mm) → the radius of the free circle about that point, mm
Clearance = Callable[[float, float], float]


@dataclass(frozen=True)
class TurnChoice:
    """Which turning gait makes a turn in place (see the module doc).

    ``gaits``: the robot's turning gaits (each must have a map); ``swept_radius_mm``: each
    one's swept circle, in the order of ``gaits`` (empty: :data:`SWEPT_RADIUS_MM`);
    ``clearance``: the free circle about a point (None: every turn fits).
    """

    gaits: tuple[Gait, ...] = (Gait.TIP,)
    swept_radius_mm: tuple[float, ...] = ()
    clearance: Clearance | None = None

    def __post_init__(self) -> None:
        if not self.gaits:
            raise ValueError("TurnChoice.gaits: a robot that plans turns needs a turning gait")
        if self.swept_radius_mm and len(self.swept_radius_mm) != len(self.gaits):
            raise ValueError(f"TurnChoice.swept_radius_mm: {len(self.swept_radius_mm)} radii "
                             f"for {len(self.gaits)} gaits")

    def radius_mm(self, gait: Gait) -> float:
        """The swept circle of one of the gaits, mm."""
        if self.swept_radius_mm:
            return self.swept_radius_mm[self.gaits.index(gait)]
        return SWEPT_RADIUS_MM[gait]

    def choose(self, x_mm: float, y_mm: float, maps: GaitMaps) -> Gait:
        """The gait to turn with at (x, y): the fastest (the maps' saturated |ω|) of those
        whose swept circle fits the free circle there, else the fastest."""
        if len(self.gaits) == 1:
            return self.gaits[0]
        fastest = sorted(self.gaits, key=lambda g: -turn_rate_max(maps, g))
        if self.clearance is None:
            return fastest[0]
        free = self.clearance(x_mm, y_mm)
        return next((g for g in fastest if self.radius_mm(g) <= free), fastest[0])


def turn_rate_max(maps: GaitMaps, gait: Gait) -> float:
    """The fastest a gait turns either way by its map, deg/s (the smaller of |ω| at the
    parameter's two limits)."""
    w_lo, w_hi = maps.for_gait(gait).omega_range()
    return min(abs(w_lo), abs(w_hi))


@dataclass(frozen=True)
class RefineConfig:
    # The gaits' frequencies. None (default): the timing the maps were measured at (their
    # model_parameters; the robot's own, derived from its joint limits by gaits.timing, when
    # the maps are the robot's) — a map holds only at its own timing, so a plan timed
    # otherwise would run at the wrong speed. The paper's (TiP 0.2 Hz, RL −0.4 Hz) when the
    # maps do not say.
    tip_frequency_hz: float | None = None
    rl_frequency_hz: float | None = None  # the sign sets the direction
    rl_fraction: float = 0.85          # isRLTraversable threshold, × ω^RL_max
    tip_cycles: int = 6
    min_turn_deg: float = 1.0
    final_turn_at_goal: bool = False
    retime_rl: bool = True
    #: the gaits that turn in place and how one is chosen (default: Turn-in-Place alone)
    turning: TurnChoice = TurnChoice()
    #: turn at no more than the rate of least drift (:func:`least_drift_rate`), in as many
    #: cycles as that takes: what the planner falls back to where the blocks at the fastest
    #: rate drift into an obstacle (planner.pipeline)
    least_drift: bool = False


@dataclass(frozen=True)
class Refined:
    """Waypoints, the (j, k) index pairs of the runs replaced by Turn-in-Place blocks, and per
    waypoint the unicycle point it sits on exactly (None inside a block)."""

    waypoints: tuple[Waypoint, ...]
    sharp_runs: tuple[tuple[int, int], ...]
    anchors: tuple[int | None, ...] = ()


def _period(m: ControlToActionMap, f_hz: float | None, paper_s: float) -> float:
    if f_hz is not None:
        return 1.0 / abs(f_hz)
    t = m.period_s
    return paper_s if t is None else t


def tip_period_s(maps: GaitMaps, cfg: RefineConfig) -> float:
    """The Turn-in-Place period the plan is timed by (see :class:`RefineConfig`)."""
    return _period(maps.tip, cfg.tip_frequency_hz, PAPER_PERIOD_S)


def turn_period_s(maps: GaitMaps, cfg: RefineConfig, gait: Gait = Gait.TIP) -> float:
    """The period a turning gait's cycles are timed by: Turn-in-Place's
    (:func:`tip_period_s`), the others' that of their map (their sources' 2.51 s if the
    map does not say)."""
    if gait is Gait.TIP:
        return tip_period_s(maps, cfg)
    return _period(maps.for_gait(gait), None, SOURCE_PERIOD_S)


def rl_period_s(maps: GaitMaps, cfg: RefineConfig) -> float:
    """The Rectilinear period the plan is timed by (see :class:`RefineConfig`)."""
    return _period(maps.rectilinear, cfg.rl_frequency_hz, 1.0 / abs(PAPER_FREQUENCY_HZ))


def _wrap(a: float) -> float:
    return (a + 180.0) % 360.0 - 180.0


def least_drift_rate(m: ControlToActionMap, samples: int = 241) -> float:
    """The turn rate |ω| (deg/s) at which a turning gait's map translates the body least per
    degree turned, |(ξ_x, ξ_y)|/|ω|, the smaller of the two senses' (the parameter sampled
    from the middle of its range to each limit).

    A map whose drift grows faster than its turn (Turn-in-Place's in the varied world with
    its servos tuned: ω levels off past 80 mm while the drift grows as Ā²) has its least
    there well inside the range; a turn at that rate takes longer and drifts least.
    """
    mid = 0.5 * (m.param_min + m.param_max)
    rates = []
    for end in (m.param_min, m.param_max):
        a = np.linspace(mid, end, samples)[1:]
        x, y, w = (np.asarray(c, dtype=float) for c in m.evaluate(a))
        per_deg = np.hypot(x, y) / np.maximum(np.abs(w), 1e-12)
        rates.append(float(np.abs(w[int(np.argmin(per_deg))])))
    return min(rates)


def _tip_cycles(dtheta: float, maps: GaitMaps, cfg: RefineConfig,
                gait: Gait = Gait.TIP) -> tuple[int, float]:
    """(number of cycles, parameter) of a block of ``gait`` turning by ``dtheta`` deg."""
    w_max = turn_rate_max(maps, gait)
    if cfg.least_drift:
        w_max = min(w_max, least_drift_rate(maps.for_gait(gait)))
    f = 1.0 / turn_period_s(maps, cfg, gait)
    least = cfg.tip_cycles if gait is Gait.TIP else 1
    n = max(least, math.ceil(abs(dtheta) * f / w_max - 1e-9))
    return n, maps.for_gait(gait).inverse_omega(dtheta * f / n)


def tip_poses(x: float, y: float, theta0: float, dtheta: float, maps: GaitMaps,
              cfg: RefineConfig, gait: Gait | None = None
              ) -> tuple[float, list[tuple[float, float, float]]]:
    """The parameter and the pose after each cycle of a block turning by ``dtheta`` with
    ``gait`` (None: the one ``cfg.turning`` chooses at (x, y)).

    Positions follow the map's own translation during the turn (Φ^TiP_x, Φ^TiP_y — 5.3 mm/s
    forward in the paper's Gazebo map), so the plan's poses are those the maps predict.
    """
    if abs(dtheta) < cfg.min_turn_deg:
        return 0.0, []
    g = cfg.turning.choose(x, y, maps) if gait is None else gait
    n, a = _tip_cycles(dtheta, maps, cfg, g)
    vx, vy, _ = maps.for_gait(g).evaluate(a)
    period = turn_period_s(maps, cfg, g)
    w = dtheta / n / period  # = Φ^TiP_ω(Ā) unless saturated; the plan's heading is exact
    out, pose = [], (x, y, theta0)
    for _ in range(n):
        pose = step_pose(pose, (float(vx), float(vy), w), period)
        out.append(pose)
    return a, out


def tip_drift(theta0: float, dtheta: float, maps: GaitMaps, cfg: RefineConfig,
              at: tuple[float, float] = (0.0, 0.0)) -> tuple[float, float]:
    """Translation (mm) of a turning block turning by ``dtheta`` from ``theta0`` at ``at``
    (where the turning gait is chosen)."""
    g = cfg.turning.choose(at[0], at[1], maps)
    _, poses = tip_poses(0.0, 0.0, theta0, dtheta, maps, cfg, g)
    return (poses[-1][0], poses[-1][1]) if poses else (0.0, 0.0)


def tip_block(x: float, y: float, theta0: float, dtheta: float, t0: float, maps: GaitMaps,
              cfg: RefineConfig) -> list[Waypoint]:
    """Turning cycles from (x, y, θ0) turning by ``dtheta`` deg, one waypoint per cycle, with
    the turning gait ``cfg.turning`` chooses there (Turn-in-Place unless told)."""
    g = cfg.turning.choose(x, y, maps)
    a, poses = tip_poses(x, y, theta0, dtheta, maps, cfg, g)
    period = turn_period_s(maps, cfg, g)
    return [Waypoint(t0 + (c + 1) * period, p[0], p[1], p[2], g, a)
            for c, p in enumerate(poses)]


def rl_line(x0: float, y0: float, x1: float, y1: float, theta: float, t0: float,
            maps: GaitMaps, cfg: RefineConfig) -> list[Waypoint]:
    """Rectilinear cycles with κ = 0 along the straight line, one waypoint per cycle."""
    d = math.hypot(x1 - x0, y1 - y0)
    if d < 1e-6:
        return []
    period = rl_period_s(maps, cfg)
    v = float(maps.rectilinear.evaluate(0.0)[0])
    n = max(1, math.ceil(d / (v * period) - 1e-9))  # never faster than the crawl (module doc)
    return [Waypoint(t0 + (c + 1) * period, x0 + (x1 - x0) * (c + 1) / n,
                     y0 + (y1 - y0) * (c + 1) / n, theta, Gait.RECTILINEAR, 0.0) for c in range(n)]


def tip_rl_tip(a: Waypoint, x1: float, y1: float, theta1: float | None, maps: GaitMaps,
               cfg: RefineConfig) -> list[Waypoint]:
    """From waypoint ``a``: turn to face (x1, y1), crawl there, turn to ``theta1`` (if given).

    The closing turn is started short of (x1, y1) by its own predicted translation so that it
    ends there; the line's direction is found by a few fixed-point steps, because the opening
    turn's translation depends on it.
    """
    qx, qy = x1, y1
    px, py = a.x_mm, a.y_mm
    direct = a.theta_deg + _wrap(math.degrees(math.atan2(qy - py, qx - px)) - a.theta_deg)
    th_line = direct
    for _ in range(4):
        bearing = a.theta_deg + _wrap(math.degrees(math.atan2(qy - py, qx - px)) - a.theta_deg)
        if abs(_wrap(bearing - direct)) > 90.0:
            # the opening turn's own drift carries the body past the target, and the line
            # from there points back: no fixed point is near; face the target as seen from
            # ``a`` (the crawl below is then short or none)
            th_line = direct
            break
        th_line = bearing
        dx1, dy1 = tip_drift(a.theta_deg, th_line - a.theta_deg, maps, cfg,
                             (a.x_mm, a.y_mm))
        px, py = a.x_mm + dx1, a.y_mm + dy1
        if theta1 is not None:
            dx2, dy2 = tip_drift(th_line, _wrap(theta1 - th_line), maps, cfg, (qx, qy))
            qx, qy = x1 - dx2, y1 - dy2
    out = tip_block(a.x_mm, a.y_mm, a.theta_deg, th_line - a.theta_deg, a.t_s, maps, cfg)
    last = out[-1] if out else a
    # crawl the way the body faces, as far as the target lies along it: when the fixed point
    # has not closed (a line short next to the turn's drift) the block misses the target
    # sideways rather than crawling where the body does not face
    u = (math.cos(math.radians(last.theta_deg)), math.sin(math.radians(last.theta_deg)))
    along = max(0.0, (qx - last.x_mm) * u[0] + (qy - last.y_mm) * u[1])
    qx, qy = last.x_mm + along * u[0], last.y_mm + along * u[1]
    out += rl_line(last.x_mm, last.y_mm, qx, qy, last.theta_deg, last.t_s, maps, cfg)
    if theta1 is not None:
        last = out[-1] if out else a
        out += tip_block(last.x_mm, last.y_mm, last.theta_deg, _wrap(theta1 - last.theta_deg),
                         last.t_s, maps, cfg)
    return out


def _arc_length(chord_mm: float, turn_deg: float) -> float:
    """Length (mm) of the constant-curvature arc of this chord turning by ``turn_deg``."""
    h = 0.5 * math.radians(turn_deg)
    return chord_mm if abs(h) < 1e-9 else chord_mm * h / math.sin(h)


def rl_step(length_mm: float, turn_deg: float, rl: ControlToActionMap,
            iterations: int = 12) -> tuple[float, float]:
    """(κ, duration s) of a Rectilinear step along an arc of ``length_mm`` turning by
    ``turn_deg``, at what the map gives at that κ (``retime_rl`` in the module doc): the
    step asks neither more speed than |v(κ)| nor more turn rate than |ω(κ)|."""
    length_mm = max(length_mm, 1e-9)  # a step that does not move: a turn, saturated
    x0, y0, _ = rl.evaluate(0.0)
    speed = math.hypot(float(x0), float(y0))
    kappa = 0.0
    for _ in range(iterations):  # a contraction: the speed varies little with κ
        kappa = rl.inverse_omega(turn_deg * speed / length_mm)
        x, y, _ = rl.evaluate(kappa)
        new = math.hypot(float(x), float(y))
        if abs(new - speed) <= 1e-12 * speed:
            break
        speed = new
    x, y, w = (float(c) for c in rl.evaluate(kappa))
    step = length_mm / math.hypot(x, y)
    if turn_deg and w:
        step = max(step, abs(turn_deg / w))  # κ saturated, or not yet converged
    return kappa, step


#: builds the block replacing points j+1..k from waypoint ``a`` (at g_j); None if it cannot
BlockBuilder = Callable[[Waypoint, int, int, "float | None"], "list[Waypoint] | None"]


def refine(traj: UnicycleTrajectory, maps: GaitMaps, cfg: RefineConfig = RefineConfig(),
           forced: frozenset[int] = frozenset(), block: BlockBuilder | None = None,
           max_widen: int = 6) -> Refined:
    """Apply the paper's pass 3 to a unicycle trajectory.

    ``forced`` marks points treated as not Rectilinear-traversable whatever their ω (the
    planner's collision repair); ``block`` replaces the straight TiP–RL–TiP block (it may
    return None, and the run is then widened by one point each way until it succeeds).
    """
    poses, omega = traj.poses, traj.inputs[:, 1]
    n = len(poses) - 1
    dt = float(traj.t_s[1] - traj.t_s[0]) if n else 0.0
    thr = cfg.rl_fraction * maps.rectilinear.omega_range()[1]
    ok = np.abs(omega) <= thr  # ok[i-1] ↔ point i
    for i in forced:
        if 1 <= i <= n:
            ok[i - 1] = False
    x0, y0, th0 = (float(v) for v in poses[0])
    wps = [Waypoint(float(traj.t_s[0]), x0, y0, th0, Gait.RECTILINEAR, 0.0)]
    anchor: list[int | None] = [0]  # MPC point a waypoint sits on exactly, else None
    runs: list[tuple[int, int]] = []
    i = 1
    while i <= n:
        if ok[i - 1]:
            last = wps[-1]
            th = last.theta_deg + _wrap(float(poses[i, 2]) - last.theta_deg)
            v_i, w_i = float(traj.inputs[i - 1, 0]), float(omega[i - 1])
            if cfg.retime_rl and v_i > 0:
                # the arc from the last waypoint (the unicycle's, v·dt long and turning ω·dt,
                # unless a block before ended a little off its point) at what the gait gives
                chord = math.hypot(float(poses[i, 0]) - last.x_mm,
                                   float(poses[i, 1]) - last.y_mm)
                turn = th - last.theta_deg
                kappa, step = rl_step(_arc_length(chord, turn), turn, maps.rectilinear)
            else:
                kappa, step = maps.rectilinear.inverse_omega(w_i), dt
            wps.append(Waypoint(last.t_s + step, float(poses[i, 0]), float(poses[i, 1]), th,
                                Gait.RECTILINEAR, kappa))
            anchor.append(i)
            i += 1
            continue
        j, k = i - 1, i
        while k < n and not ok[k]:
            k += 1
        widened = 0
        made: list[Waypoint] | None
        while True:
            final = None if (k == n and not cfg.final_turn_at_goal) else float(poses[k, 2])
            if block is None:
                made = tip_rl_tip(wps[-1], float(poses[k, 0]), float(poses[k, 1]), final,
                                  maps, cfg)
                break
            made = block(wps[-1], j, k, final)
            if made is not None or (j == 0 and k == n) or widened >= max_widen:
                break
            widened += 1
            if j > 0:  # widen the run: start at the previous point the plan passes exactly
                wps.pop()
                anchor.pop()
                while anchor[-1] is None:
                    wps.pop()
                    anchor.pop()
                j = anchor[-1]
            k = min(n, k + 1)
            while k < n and not ok[k]:
                k += 1
        if made is None:
            raise PlanningError(f"pass 3: no collision-free block replaces points {j}..{k}")
        while runs and runs[-1][1] >= j:  # a widened run swallows earlier ones it reaches
            runs.pop()
        runs.append((j, k))
        wps += made
        anchor += [None] * (len(made) - 1) + [k] if made else []
        i = k + 1
    return Refined(tuple(wps), tuple(runs), tuple(anchor))


def from_polyline(start: tuple[float, float, float], vertices: np.ndarray, maps: GaitMaps,
                  cfg: RefineConfig = RefineConfig(), t0_s: float = 0.0) -> tuple[Waypoint, ...]:
    """A plan straight from a polyline (the seed): at every corner a Turn-in-Place block, along
    every edge Rectilinear cycles with κ = 0 — the same blocks as pass 3. Each edge ends short
    of its corner by the predicted translation of the turn made there, so the turn happens
    about the corner."""
    wps = [Waypoint(t0_s, float(start[0]), float(start[1]), float(start[2]), Gait.RECTILINEAR, 0.0)]
    pts = np.asarray(vertices, dtype=float)
    for i in range(1, len(pts)):
        cur = wps[-1]
        v = pts[i]
        if math.hypot(v[0] - cur.x_mm, v[1] - cur.y_mm) < 1e-6:
            continue
        tx, ty = float(v[0]), float(v[1])
        if i + 1 < len(pts):
            th_in = math.degrees(math.atan2(v[1] - pts[i - 1][1], v[0] - pts[i - 1][0]))
            th_out = math.degrees(math.atan2(pts[i + 1][1] - v[1], pts[i + 1][0] - v[0]))
            dx, dy = tip_drift(th_in, _wrap(th_out - th_in), maps, cfg, (tx, ty))
            tx, ty = tx - dx, ty - dy
        wps += tip_rl_tip(cur, tx, ty, None, maps, cfg)
    return tuple(wps)
