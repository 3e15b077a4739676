"""The tracker in closed loop with a kinematic robot and the real command latency.

The robot moves by the control-to-action maps (:mod:`planner.kinematic`), but the parameter
it moves by is the one the real :class:`~gaits.engine.GaitEngine` runs: the engine is stepped
with probe tables whose "joint angles" carry the gait's parameter and a weight per gait, so
its blend mixes parameters exactly as it mixes joint targets, and every scheduling rule of
the engine (a new command waits for the running gait's cycle boundary, or not, then blends
over ``blend_s``) acts here as it does on the robot. The loop is the daemon's: every control
cycle the tracker turns (plan, waypoint, pose, plan time) into a command and hands it to the
engine.

What it leaves out: the gait's motion within a cycle (the maps are cycle averages) and the
dynamics of the body — except, optionally (:class:`BendResponse`), the one transient that
matters to the tracker: bending the body to a new κ moves the body frame at once, the wrong
way. It is the cheap model in which the tracker's limit cycle shows; the lockstep scenario
(``snakectl scenario``) is the expensive confirmation.

Units: mm, deg, s. Pure: no clock, no files.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from gaits.engine import GaitCommand, GaitEngine
from gaits.maps import GaitMaps
from gaits.names import MAPPED_GAITS, Gait
from gaits.registry import get_gait
from gaits.robot import Robot
from gaits.timing import chain_params
from planner.kinematic import step_pose
from planner.plan import Plan, Waypoint
from planner.tracker import TrackerGains, track


class _ProbeTable:
    """Stands in for a joint table: q = (param at the gait's slot, weight 1 at its slot),
    a gait's slot its index in :data:`~gaits.names.MAPPED_GAITS` (the gaits the tracker
    commands)."""

    def __init__(self, slot: int, n: int) -> None:
        self._slot, self._n = slot, n

    def joint_targets_and_rates(self, param: float, phase: float
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        q = np.zeros(self._n)
        q[self._slot] = param
        q[len(MAPPED_GAITS) + self._slot] = 1.0
        return q, np.zeros(self._n), np.zeros(self._n)

    def joint_targets(self, param: float, phase: float) -> np.ndarray:
        return self.joint_targets_and_rates(param, phase)[0]


@dataclass(frozen=True)
class BendResponse:
    """How the body frame moves when the Rectilinear κ changes by dκ (at once, not averaged).

    The frame's origin is the middle link, the apex of the arc: as the body bends, friction
    keeps its contact-weighted centre where it was, so the frame moves a lateral
    ``-lateral_mm2·dκ`` in its own y (κL²/24 for a uniform arc on the ground; the articulated
    robot: ≈ 22 mm per 1e−3/mm, 14–31 mm over the phases). Its heading turns by
    ``(heading_mean + heading_cos·cos 2πφ + heading_sin·sin 2πφ)·dκ`` deg at the phase φ
    where the change happens: the contact set of the wave is not symmetric head to tail.
    Both are the wrong way — a +κ asks for a left turn (Φ^RL_ω > 0), the frame first steps
    right — so κ acts on the pose through a right-half-plane zero.
    """

    lateral_mm2: float = 0.0  # mm per (1/mm)
    heading_mean: float = 0.0  # deg per (1/mm)
    heading_cos: float = 0.0
    heading_sin: float = 0.0

    def heading_deg(self, d_kappa: float, phase: float) -> float:
        a = 2.0 * math.pi * phase
        return (self.heading_mean + self.heading_cos * math.cos(a)
                + self.heading_sin * math.sin(a)) * d_kappa


#: the articulated robot (sim.robot_physics, default model), measured with the gait engine:
#: RL at κ = 0, a step to 1e−3/mm blended over 0.2 s at 8 phases; heading jump −5.3…+3.5°
#: (the old cycle-boundary switch sat at the worst, −5.3°), lateral jump −14…−28 mm — on the
#: −0.4 Hz crawl; re-measured on the robot's −0.25 Hz crawl with the 1.25 s retune blend:
#: −6.0…+3.7° and −17…−29 mm, the same within the phase spread, so it is kept
ARTICULATED_BEND = BendResponse(lateral_mm2=22_000.0, heading_mean=-870.0,
                                heading_cos=-3740.0, heading_sin=1200.0)


@dataclass(frozen=True)
class ClosedLoopRun:
    """Per control cycle: time, pose, the parameter the tracker commanded and the one run."""

    t_s: np.ndarray  # (N,)
    pose: np.ndarray  # (N, 3) x_mm, y_mm, theta_deg
    commanded: np.ndarray  # (N,) tracker output (κ for RL, Ā for TiP)
    effective: np.ndarray  # (N,) the parameter the robot moves by (blended)
    gait: tuple[str | None, ...]  # the gait the engine runs
    index: np.ndarray  # (N,) waypoint tracked
    done: bool
    notes: dict[str, float] = field(default_factory=dict)


def run_closed_loop(plan: Plan, maps: GaitMaps, robot: Robot,
                    gains: TrackerGains | None = None, *, rate_hz: float = 100.0,
                    blend_s: float = 0.5, duration_s: float | None = None,
                    start: tuple[float, float, float] | None = None,
                    pose_noise: tuple[float, float] = (0.0, 0.0), omega_bias_deg_s: float = 0.0,
                    bend: BendResponse | None = None, seed: int = 0) -> ClosedLoopRun:
    """Track ``plan`` from ``start`` (default: its first waypoint) for ``duration_s``.

    ``pose_noise`` = (mm, deg) standard deviations added to the pose the tracker sees;
    ``omega_bias_deg_s`` is added to the robot's turn rate (a map that is a little off);
    ``bend`` moves the body frame when the running κ changes (None: not at all).
    Stops early when the tracker reports the plan done.
    """
    n = robot.joint_count
    if n < 2 * len(MAPPED_GAITS):
        raise ValueError(f"the probe tables need ≥ {2 * len(MAPPED_GAITS)} joints, robot has {n}")
    tables = {g: _ProbeTable(i, n) for i, g in enumerate(MAPPED_GAITS)}
    # the engine calls only joint_targets_and_rates (gaits.engine.JointTargets), which the
    # probes have
    engine = GaitEngine(robot, tables, blend_s=blend_s)
    rng = np.random.default_rng(seed)
    w0 = plan.waypoints[0]
    pose = start or (w0.x_mm, w0.y_mm, w0.theta_deg)
    dt = 1.0 / rate_hz
    t_end = duration_s if duration_s is not None else 1.5 * plan.duration_s + 30.0
    ts, poses, cmds, effs, idx = [], [], [], [], []
    gaits: list[str | None] = []
    index, t, done = 1, 0.0, False
    gait_t = 0.0  # the gait engine's clock: it stands through a plan's holds
    last_kappa = 0.0
    while t < t_end - 1e-9:
        seen = (pose[0] + rng.normal(0, pose_noise[0]), pose[1] + rng.normal(0, pose_noise[0]),
                pose[2] + rng.normal(0, pose_noise[1]))
        tc = track(plan, index, seen, w0.t_s + t, maps, gains or TrackerGains.for_maps(maps))
        index = tc.index
        if tc.done:
            done = True
            break
        if tc.gait == Gait.HOLD:  # a wait: the gait's clock stands, the body stays, as the
            ts.append(t)  # daemon's does
            poses.append(pose)
            cmds.append(0.0)
            effs.append(0.0)
            gaits.append(None)
            idx.append(index)
            t += dt
            continue
        lim = get_gait(tc.gait).limit
        engine.command(GaitCommand(tc.gait, min(max(tc.param, -lim), lim)), gait_t)
        out = engine.update(gait_t)
        gait_t += dt
        xi, eff, kappa = _velocity(maps, out.q_rad)
        if bend is not None and kappa != last_kappa:
            pose = _bend(pose, kappa - last_kappa, out.phase, bend)
        last_kappa = kappa
        ts.append(t)
        poses.append(pose)
        cmds.append(tc.param)
        effs.append(eff)
        gaits.append(out.gait)
        idx.append(index)
        pose = step_pose(pose, (xi[0], xi[1], xi[2] + omega_bias_deg_s), dt)
        t += dt
    return ClosedLoopRun(np.array(ts), np.array(poses).reshape(-1, 3), np.array(cmds),
                         np.array(effs), tuple(gaits), np.array(idx), done)


def _velocity(maps: GaitMaps, q: np.ndarray
              ) -> tuple[tuple[float, float, float], float, float]:
    """Body velocity of the probe output (each gait's map at its blended parameter,
    weighted), the weighted parameter, and the κ the body is bent to (weight × κ)."""
    xi = np.zeros(3)
    eff = 0.0
    for i, g in enumerate(MAPPED_GAITS):
        w = float(q[len(MAPPED_GAITS) + i])
        if w > 1e-12:
            p = float(q[i]) / w
            xi += w * np.array(maps.for_gait(g).evaluate(p), dtype=float)
            eff += w * p
    kappa = float(q[MAPPED_GAITS.index(Gait.RECTILINEAR)])
    return (float(xi[0]), float(xi[1]), float(xi[2])), eff, kappa


def _bend(pose: tuple[float, float, float], d_kappa: float, phase: float, bend: BendResponse
          ) -> tuple[float, float, float]:
    x, y, th = pose
    dy = -bend.lateral_mm2 * d_kappa
    c, s = math.cos(math.radians(th)), math.sin(math.radians(th))
    return x - s * dy, y + c * dy, th + bend.heading_deg(d_kappa, phase)


def arc_plan(maps: GaitMaps, robot: Robot, curvature_per_mm: float, duration_s: float,
             start: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Plan:
    """A Rectilinear reference of constant κ: one waypoint per gait cycle, where the map
    takes the robot (κ = 0: a straight line)."""
    spec = get_gait(Gait.RECTILINEAR)
    period = spec.period_s(chain_params(spec, curvature_per_mm, robot))
    vx, vy, w = maps.rectilinear.evaluate(curvature_per_mm)
    xi = (float(vx), float(vy), float(w))
    wps = [Waypoint(0.0, *start, Gait.RECTILINEAR, 0.0)]
    pose = start
    for c in range(1, int(duration_s / period) + 1):
        pose = step_pose(pose, xi, period)
        wps.append(Waypoint(c * period, *pose, Gait.RECTILINEAR, curvature_per_mm))
    return Plan(robot.name, "2026-01-01T00:00:00+00:00", "arc", tuple(wps))


# ---------------------------------------------------------------------- measures
@dataclass(frozen=True)
class TrackingFigures:
    """How well a run followed its reference, after the settling time."""

    heading_error_max_deg: float  # |robot heading − path heading|, largest
    heading_error_pp_deg: float  # peak to peak of the heading error
    lateral_error_max_mm: float  # |signed distance from the path|, largest
    lateral_error_rms_mm: float
    sign_changes_per_min: float  # of the parameter the robot runs (κ), beyond ±eps
    saturated_fraction: float  # of the time at ≥ 95 % of the gait's limit


def path_errors(plan: Plan, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(heading error deg, signed lateral error mm, left positive) of each pose against the
    plan's polyline: the nearest segment, its heading interpolated along it."""
    w = plan.waypoints
    p = np.array([(a.x_mm, a.y_mm) for a in w])
    th = np.array([a.theta_deg for a in w])
    a, b = p[:-1], p[1:]
    d = b - a
    ln2 = np.maximum((d * d).sum(1), 1e-12)
    he, le = np.empty(len(pose)), np.empty(len(pose))
    for k, (x, y, h) in enumerate(pose):
        u = np.clip(((x - a[:, 0]) * d[:, 0] + (y - a[:, 1]) * d[:, 1]) / ln2, 0.0, 1.0)
        c = a + u[:, None] * d
        dist2 = ((c - (x, y)) ** 2).sum(1)
        j = int(np.argmin(dist2))
        ref = th[j] + u[j] * (th[j + 1] - th[j])
        he[k] = (h - ref + 180.0) % 360.0 - 180.0
        cross = d[j, 0] * (y - a[j, 1]) - d[j, 1] * (x - a[j, 0])
        le[k] = math.copysign(math.sqrt(dist2[j]), cross)
    return he, le


def figures(run: ClosedLoopRun, plan: Plan, settle_s: float = 0.0, gait: str = Gait.RECTILINEAR,
            eps: float | None = None) -> TrackingFigures:
    """The figures of ``run`` from ``settle_s`` on. Sign changes count only swings from
    beyond −eps to beyond +eps or back (default eps: 10 % of the limit), not noise about 0."""
    keep = run.t_s >= settle_s
    he, le = path_errors(plan, run.pose[keep])
    lim = get_gait(gait).limit
    eps = 0.1 * lim if eps is None else eps
    sel = np.array([g == gait for g in run.gait])[keep]
    p = run.effective[keep][sel]
    return TrackingFigures(
        float(np.max(np.abs(he))), float(np.ptp(he)), float(np.max(np.abs(le))),
        float(np.sqrt(np.mean(le ** 2))), _sign_changes(p, eps) * 60.0 / _span(run.t_s[keep]),
        float(np.mean(np.abs(p) >= 0.95 * lim)) if p.size else 0.0)


def _span(t: Sequence[float] | np.ndarray) -> float:
    return max(float(t[-1] - t[0]), 1e-9) if len(t) else 1e-9


def _sign_changes(p: np.ndarray, eps: float) -> int:
    """Sign changes of ``p`` with hysteresis: a change counts once |p| > eps the other way."""
    n, last = 0, 0.0
    for v in p:
        if abs(v) <= eps:
            continue
        s = math.copysign(1.0, v)
        if last and s != last:
            n += 1
        last = s
    return n
