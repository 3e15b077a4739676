"""Trajectory tracking (the paper's section IV-D): proportional feedback with feed-forward.

:func:`track` is a pure function of the plan, the index of the waypoint being tracked, the
robot's pose and the time. With g_err = g⁻¹·g_i (waypoint i in the robot's frame) and
(x_err, y_err, θ_err) its parts::

    ω_fb = k_θ^RL·θ_err + k_y^RL·y_err      (waypoint gait RL)
    ω_fb = k_θ^TiP·θ_err                    (waypoint gait TiP)
    κ   = (Φ^RL_ω)⁻¹(Φ^RL_ω(κ_i) + ω_fb),  Ā = (Φ^TiP_ω)⁻¹(Φ^TiP_ω(Ā_i) + ω_fb)  (saturated)

The waypoint index advances once the waypoint's time has come and the forward error
x_err ≤ d̄_err; while x_err > d̄_err the robot keeps tracking the same waypoint. One addition
to the paper: a Rectilinear waypoint the robot has already passed (x_err ≤ 0) is left at once,
because the gait has one speed and cannot wait for the schedule — otherwise the robot would
overshoot the next Turn-in-Place spot. Tracking
ends at the last waypoint once the robot is within ``goal_tolerance_mm`` of it (or, if it
overshoots, once x_err < 0).

Units: mm, deg, s; gains k_θ in 1/s (deg/s per deg), k_y in deg/(s·mm).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from gaits.errors import ConfigError
from gaits.maps import GaitMaps
from planner.plan import Plan


@dataclass(frozen=True)
class TrackerGains:
    """Gains and thresholds, with the reasons for the defaults.

    - ``k_theta_tip`` = 0.2 1/s = f^TiP: a heading error is closed over about one 5 s
      Turn-in-Place cycle, the interval at which waypoints come.
    - ``k_theta_rl`` = 0.1 1/s and ``k_y_rl`` = 0.011 deg/(s·mm): the pose does not answer
      a κ step the way the unicycle does. Bending the body moves its frame at once the wrong
      way — ≈ 22 mm sideways and, by the phase of the wave, −5…+3.5° per 1e−3/mm
      (:data:`planner.closed_loop.ARTICULATED_BEND`, measured on the articulated robot) —
      against a turn of only Φ^RL_ω ≈ 0.95 deg/s per 1e−3/mm: right-half-plane zeros near
      0.13 1/s (lateral) and 0.18 1/s (heading). The loop must stay well below them: with
      ÿ = v·θ̇, θ̇ = −k_θ·θ − k_y·y, s² + k_θ s + k_y v = 0, k_θ = 0.1 puts the closed-loop
      poles at ≈ 0.05 1/s, and k_y = k_θ²/(4v) (in rad, v = Φ^RL_x = 13.0 mm/s of
      maps/articulated.json, the robot's −0.25 Hz crawl) makes them critically damped (at the
      paper's 36 mm/s: ζ ≈ 0.6).
      The paper-style 0.2 1/s and 0.016 deg/(s·mm) (critical at 36 mm/s) sat on the zeros:
      in the lockstep scenario κ went bang-bang between its limits, ±20° of heading.
    - ``forward_error_mm`` d̄_err = 20 mm: the robot turns in place within 20 mm of the planned
      spot, which keeps its swept sectors inside the planner's clearance margin (≥ 35 mm at
      25 mm cells); a larger value lets a late robot start a Turn-in-Place short of its spot.
    - ``goal_tolerance_mm`` = 50 mm: half the plan's acceptance radius.
    """

    k_theta_rl: float = 0.1
    k_y_rl: float = 0.011
    k_theta_tip: float = 0.2
    forward_error_mm: float = 20.0
    goal_tolerance_mm: float = 50.0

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
    """What to run now: gait ("RL"/"TiP") and parameter, the waypoint tracked, the errors."""

    index: int
    gait: str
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
        due = t_s >= w.t_s and (w.gait == "TiP" or ex <= gains.forward_error_mm)
        passed = w.gait == "RL" and ex <= 0.0  # a crawl cannot wait: take the next one
        if i < last and (due or passed):
            i += 1
            continue
        break
    # a crawl ends when it gets there (it cannot wait); a turn in place when its time is up
    done = (i == last and (math.hypot(ex, ey) <= gains.goal_tolerance_mm or ex < 0.0)
            and (w.gait == "RL" or t_s >= w.t_s))
    if w.gait == "RL":
        m = maps.rectilinear
        w_fb = gains.k_theta_rl * eth + gains.k_y_rl * ey
    else:
        m = maps.tip
        w_fb = gains.k_theta_tip * eth
    param = m.inverse_omega(m.omega(w.param) + w_fb)
    return TrackCommand(i, w.gait, param, w_fb, ex, ey, eth, done)
