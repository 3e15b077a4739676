"""Trajectory tracking (the paper's section IV-D): proportional feedback with feed-forward.

:func:`track` is a pure function of the plan, the index of the waypoint being tracked, the
robot's pose and the time. With g_err = g⁻¹·g_i (waypoint i in the robot's frame) and
(x_err, y_err, θ_err) its parts::

    ω_fb = k_θ^RL·θ_err + k_y^RL·y_err      (waypoint gait rectilinear)
    ω_fb = k_θ^TiP·θ_err                    (waypoint gait tip, or another turning gait)
    κ   = (Φ^RL_ω)⁻¹(Φ^RL_ω(κ_i) + ω_fb),  Ā = (Φ^TiP_ω)⁻¹(Φ^TiP_ω(Ā_i) + ω_fb)  (saturated)

The waypoint index advances once the waypoint's time has come and the forward error
x_err ≤ d̄_err (a turn in place: once its time has come); while x_err > d̄_err the robot
keeps tracking the same waypoint. A turning gait other than Turn-in-Place is tracked as
Turn-in-Place is, through its own map. One addition
to the paper: a Rectilinear waypoint the robot has already passed (x_err ≤ 0) is left at once,
because the gait has one speed and cannot wait for the schedule — otherwise the robot would
overshoot the next Turn-in-Place spot. Tracking
ends at the last waypoint once the robot is within ``goal_tolerance_mm`` of it (or, if it
overshoots, once x_err < 0).

A ``hold`` waypoint (a plan's wait) is tracked by no gait: the command is ``hold``
(param 0) until its time has come, and the caller keeps the robot still meanwhile — the
daemon freezes its gait where it is and runs the plan's clock on; the next waypoint is
tracked from wherever the hold left the robot.

Units: mm, deg, s; gains k_θ in 1/s (deg/s per deg), k_y in deg/(s·mm).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from gaits.errors import ConfigError
from gaits.maps import GaitMaps
from gaits.names import Gait
from planner.plan import Plan

#: the crawl's speed Φ^RL_x(0) the default gains are derived for: maps/mujoco.json, the
#: robot's Rectilinear in the world the simulated robot runs in by default (tests check the
#: two agree). The daemon derives its gains from the maps it loads (:meth:`for_maps`).
DESIGN_CRAWL_SPEED_MM_S = 35.86
#: the Turn-in-Place period the default gain is derived for (the robot's, the paper's 5 s)
DESIGN_TIP_PERIOD_S = 5.0
#: k_θ^RL per mm/s of crawl: 0.1 1/s at 13.0 mm/s, the gain the lockstep scenario showed
#: clear of the bend's right-half-plane zeros (see :class:`TrackerGains`)
K_THETA_RL_PER_SPEED = 0.1 / 13.0


@dataclass(frozen=True)
class TrackerGains:
    """Gains and thresholds, with the reasons for the defaults (:meth:`for_speed` derives
    them; the defaults are its values at the robot's speeds).

    - ``k_theta_tip`` = 1/T^TiP = 0.2 1/s at the robot's T = 5 s: a heading error is closed
      over about one Turn-in-Place cycle, the interval at which waypoints come.
    - ``k_theta_rl`` = v/130 mm and ``k_y_rl`` = k_θ²/(4v): the pose does not answer a κ
      step the way the unicycle does. Bending the body moves its frame at once the wrong
      way — ≈ b = 22 mm sideways and, by the phase of the wave, h = −5…+3.5° per 1e−3/mm
      (:data:`planner.closed_loop.ARTICULATED_BEND`, geometric: it does not depend on the
      speed) — while the turn it asks for is Φ^RL_ω ≈ c·v·κ (a body crawling along its arc,
      c ≈ 0.77). With θ/κ = Φ^RL_ω/s − h and y/κ = v·θ/(κ s) − b the right-half-plane zeros
      sit at s = Φ^RL_ω/h (heading) and s ≈ √(v·Φ^RL_ω/b) (lateral): both grow in
      proportion to the crawl speed v (0.13 and 0.18 1/s at 13.0 mm/s). The loop must stay
      well below them, so its gain scales with v: k_θ = v·(0.1 1/s)/(13.0 mm/s) keeps the
      ratio the lockstep scenario showed free of the limit cycle (the paper-style 0.2 1/s
      at 13 mm/s sat on the zeros: κ went bang-bang between its limits, ±20° of heading).
      With ÿ = v·θ̇, θ̇ = −k_θ·θ − k_y·y the loop is s² + k_θ s + k_y v = 0; k_y = k_θ²/(4v)
      (in rad) makes it critically damped, both poles at k_θ/2. At 18.4 mm/s (the first
      articulated maps at the new limits): k_θ = 0.142 1/s, k_y = 0.0156 deg/(s·mm), the
      poles at 0.071 1/s — a heading error closes over ≈ 2/0.071 s ≈ 28 s, ≈ 520 mm of
      crawl, the same distance as at 13 mm/s. The gains follow the maps' crawl
      (:meth:`for_maps`, what the daemon uses): the defaults are those of maps/mujoco.json
      (35.86 mm/s: k_θ = 0.276 1/s), the articulated maps' 14.65 mm/s gives 0.113 1/s.
    - ``forward_error_mm`` d̄_err = 20 mm: the robot turns in place within 20 mm of the planned
      spot, which keeps its swept sectors inside the planner's clearance margin (≥ 35 mm at
      25 mm cells); a larger value lets a late robot start a Turn-in-Place short of its spot.
    - ``goal_tolerance_mm`` = 50 mm: half the plan's acceptance radius.
    """

    k_theta_rl: float = K_THETA_RL_PER_SPEED * DESIGN_CRAWL_SPEED_MM_S
    k_y_rl: float = math.degrees((K_THETA_RL_PER_SPEED * DESIGN_CRAWL_SPEED_MM_S) ** 2
                                 / (4.0 * DESIGN_CRAWL_SPEED_MM_S))
    k_theta_tip: float = 1.0 / DESIGN_TIP_PERIOD_S
    forward_error_mm: float = 20.0
    goal_tolerance_mm: float = 50.0

    @classmethod
    def for_speed(cls, crawl_speed_mm_s: float, tip_period_s: float, **others: float
                  ) -> TrackerGains:
        """The gains derived (see the class doc) for a crawl at ``crawl_speed_mm_s``
        (Φ^RL_x(0)) and Turn-in-Place cycles of ``tip_period_s``.

        Raises:
            ConfigError: a speed or period that is not a finite number > 0.
        """
        for key, v in (("crawl_speed_mm_s", crawl_speed_mm_s), ("tip_period_s", tip_period_s)):
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                raise ConfigError(key, v, "must be a finite number > 0")
        k = K_THETA_RL_PER_SPEED * crawl_speed_mm_s
        return cls(k_theta_rl=k, k_y_rl=math.degrees(k * k / (4.0 * crawl_speed_mm_s)),
                   k_theta_tip=1.0 / tip_period_s, **others)

    @classmethod
    def for_maps(cls, maps: GaitMaps, **others: float) -> TrackerGains:
        """The gains derived for the speeds of ``maps``: its crawl Φ^RL_x(0) and the period
        its Turn-in-Place map was measured at (the robot's 5 s where the map does not say).

        Raises:
            ConfigError: a map whose crawl at κ = 0 is not forward (> 0 mm/s).
        """
        period = maps.tip.period_s or DESIGN_TIP_PERIOD_S
        return cls.for_speed(float(maps.rectilinear.evaluate(0.0)[0]), period, **others)

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str | None = None) -> TrackerGains:
        """Gains from configuration (keys as the fields; missing keys keep their defaults).

        Raises:
            ConfigError: an unknown key, or a value that is not a finite number ≥ 0.
        """
        out = {}
        for key, v in data.items():
            if key not in cls.__dataclass_fields__:
                raise ConfigError(key, v, "unknown tracker setting; known: "
                                  + ", ".join(cls.__dataclass_fields__), source)
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                    or v < 0:
                raise ConfigError(key, v, "must be a finite number >= 0", source)
            out[key] = float(v)
        return cls(**out)


@dataclass(frozen=True)
class TrackCommand:
    """What to run now: gait and parameter, the waypoint tracked, the errors."""

    index: int
    gait: Gait
    param: float
    omega_fb_deg_s: float
    x_err_mm: float
    y_err_mm: float
    theta_err_deg: float
    done: bool


def pose_error(pose: tuple[float, float, float], x_mm: float, y_mm: float, theta_deg: float
               ) -> tuple[float, float, float]:
    """(x_err, y_err, θ_err) of g⁻¹·g_i: the waypoint in the robot's frame; θ_err in (−180, 180]."""
    x, y, th = pose
    c, s = math.cos(math.radians(th)), math.sin(math.radians(th))
    dx, dy = x_mm - x, y_mm - y
    dth = (theta_deg - th + 180.0) % 360.0 - 180.0
    return c * dx + s * dy, -s * dx + c * dy, dth


def track(plan: Plan, index: int, pose: tuple[float, float, float], t_s: float,
          maps: GaitMaps, gains: TrackerGains = TrackerGains()) -> TrackCommand:
    """The command at time ``t_s`` for a robot at ``pose`` tracking waypoint ``index``.

    ``t_s`` is on the plan's clock (the waypoints' ``t_s``). Call with ``index = 1`` first,
    then with the returned index.
    """
    wps = plan.waypoints
    last = len(wps) - 1
    i = min(max(index, 1 if last >= 1 else 0), last)
    while True:
        w = wps[i]
        ex, ey, eth = pose_error(pose, w.x_mm, w.y_mm, w.theta_deg)
        # the forward-error hold applies to crawls; a turn in place cannot close it
        due = t_s >= w.t_s and (w.gait != Gait.RECTILINEAR or ex <= gains.forward_error_mm)
        passed = w.gait == Gait.RECTILINEAR and ex <= 0.0  # a crawl cannot wait: go on
        if i < last and (due or passed):
            i += 1
            continue
        break
    # a crawl ends when it gets there (it cannot wait); a turn in place when its time is up
    done = (i == last and (math.hypot(ex, ey) <= gains.goal_tolerance_mm or ex < 0.0)
            and (w.gait == Gait.RECTILINEAR or t_s >= w.t_s))
    if w.gait == Gait.HOLD:  # a wait: no gait, no feedback (the caller holds the robot)
        return TrackCommand(i, w.gait, 0.0, 0.0, ex, ey, eth, i == last and t_s >= w.t_s)
    if w.gait == Gait.RECTILINEAR:
        m = maps.rectilinear
        w_fb = gains.k_theta_rl * eth + gains.k_y_rl * ey
    else:  # Turn-in-Place, or another turning gait of the robot's, by its own map
        m = maps.for_gait(w.gait)
        w_fb = gains.k_theta_tip * eth
    param = m.inverse_omega(m.omega(w.param) + w_fb)
    return TrackCommand(i, w.gait, param, w_fb, ex, ey, eth, done)
