"""The robot's own pose estimate, a cycle at a time, from what the robot knows.

:class:`OnboardEstimator` is what the daemon (and the drift bench) runs each control cycle.
It turns the cycle's inputs into the EKF's (:class:`planner.estimator.Estimator`):

- **the joints the drives report** → the kinematic odometry (:mod:`gaits.odometry`): the
  chain laid on the ground, its contact points' motion; and the IMU link's rotation in the
  body frame at the cycle's two ends;
- **the gyro's three axes** (the IMU node's reading, carried over CAN; sensor axes) →
  turned into the link's axes, its rest bias taken off (below), and with the link's
  rotation from the joints, the body frame's turn over the cycle
  (:func:`gaits.odometry.body_turn_of`): the heading's measurement;
- **the running gait and its parameter** → the maps' body velocity (``odometry = "maps"``,
  the default): the translation while a gait runs. The drift bench measured it 1.4 % of
  the distance (mean; 3.6 % worst) against the kinematic odometry's 30 % (its contacts
  slide in the MuJoCo world: ``docs/estimation.md``). While the gait blends in (from a
  hold, the straight body or another gait) the translation is the kinematic increment's:
  the shape changes with the contacts where they are, and the maps know only the steady
  crawl (a crawl from rest: 10 mm off after 0.4 s, against 30 mm on the maps). With
  ``"kinematic"``, or for a gait without maps, the kinematic increment is used while
  moving too. Either way its
  heading is not used while a gait runs and a gyro is heard (Turn-in-Place turns by
  sliding its contacts: the gyro carries the heading); without a gyro the increment's
  heading is used with the drift figures' variance.
- **standing** (no gait running and the joints still): the kinematic increment (≈ zero, with the
  fit's small covariance): a zero-velocity update that holds the position and teaches the filter
  the gyro's z bias; while the joints are still (no joint moved two encoder counts in the cycle)
  the gyro's three-axis mean is also taken as its rest bias (an average over
  ``rest_bias_window_s``), subtracted before the body's turn is formed — a link that pitches 40°
  in Rectilinear would otherwise turn a horizontal axis's bias into heading. While the joints
  come to rest after a gait stops (a pause, a held plan) the body is not standing: the kinematic
  increment gives the translation and the gyro the heading, as in a gait (the contacts slide as
  the body settles, and a fit that trusted its own heading would pull the gyro's bias towards its
  error).
- **absolute fixes** (the pose source: motion capture, a camera) → the EKF's late-fix
  update, stamped ``arrival − fix_latency_s`` on the daemon's clock (a source's own stamps
  are on its clock, not the daemon's: its latency is a property of the source, measured
  once, and given in the configuration).

**The window.** The filter steps once every ``step_s`` (50 ms: 20 Hz), not every cycle.
The cycles in between only gather: the gyro's rotations multiplied into a quaternion (a
product, which keeps the coning a sum of rates would lose), the time each gait ran and its
parameter's integral (the maps evaluated once, at the window's mean parameter), whether the
joints stayed still and whether a gait blended in. At the window's end the chain is laid
on the ground once (the IMU link's rotation, the joints' increment where it is used) and
the filter steps. A fix taken after the filter's last step waits for the next. The daemon's
pose is thus at most one window old (1.8 mm at the fastest crawl).

**Starting and re-starting.** There is no estimate until a fix starts one (the robot is
told where it is); it is *confirmed* when a later fix passes the χ² gate against it — until
then the daemon does not track a plan on it (a first fix that is an outlier would
otherwise steer the robot from a pose 2 m off). A run of ``restart_outliers`` fixes refused
by the gate that agree with one another (within ``restart_agree_mm`` and
``restart_agree_deg`` of the newest, after what the robot can move between them) means the
estimate, not the fixes, is wrong (the robot was carried): the estimate re-starts from the
newest (the daemon drops a plan when that moves it past its bounds). :meth:`restart`
drops the estimate (after a reset).

**The pause rule** is the daemon's (:class:`firmware_host.cycle.ControllerConfig`): it reads
:attr:`position_2sigma_mm` and :attr:`heading_2sigma_deg`.

Pure: no clock, no I/O; the caller hands it the time. Never raises on bad input in the
loop: a bad fix or reading is refused and counted (:attr:`refusal_counts`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from gaits.arrays import FloatArray
from gaits.errors import ConfigError
from gaits.maps import ControlToActionMap, GaitMaps
from gaits.odometry import (
    Increment,
    KinematicOdometry,
    KinematicOdometryConfig,
    body_turn_of,
)
from gaits.robot import Robot
from planner.dead_reckoning import body_velocity
from planner.estimator import Ellipse, Estimator, EstimatorConfig, Fix, FixOutcome, Odometry

_DEG = math.pi / 180.0
ODOMETRY_SOURCES = ("maps", "kinematic")


@dataclass(frozen=True)
class OnboardConfig:
    """The onboard estimate's settings (the daemon's ``[estimator]`` table; reasons in the
    module doc and :mod:`planner.estimator`).

    - ``odometry``: ``"maps"`` or ``"kinematic"`` (the translation while a gait runs).
    - ``fix_latency_s``: how long after it was true a fix arrives (the source's latency;
      0.01 s, the default motion capture's).
    - ``fix_sigma_mm``, ``fix_sigma_deg``: a fix's σ against the body frame the estimate
      carries — 3 mm and 1.5°. The source measures the body (1 mm and 0.2° for the default
      motion capture), the estimate carries the body frame of the chain as the joints lay it
      on the ground (:func:`gaits.odometry.grounded_points`): on a tight Rectilinear arc
      (κ = −1.5e−3 1/mm) the two differ by up to ±2.5° and ±6 mm over a gait cycle (the
      chain rolls and lifts as the joints do not say; measured as the innovations of 50 Hz
      fixes in the MuJoCo corridor). At 2 mm and 0.5° the gate refused 2 % of those fixes
      and the estimate re-started 37 times in 150 s. A fix trusted less costs only a slower
      pull; one trusted more than it deserves is refused.
    - ``restart_outliers`` = 3 agreeing refused fixes re-start the estimate, when they lie
      within ``restart_agree_mm`` = 100 mm and ``restart_agree_deg`` = 10° of the newest
      after what the estimator's speed and turn-rate bounds for a cycle without odometry
      allow between them. An outlier of 0.3–2 m in a random direction agrees with another by
      chance about once in 10⁴; three in a row at 5 % outliers, never in practice.
    - ``step_s`` = 0.05 s: the filter steps at 20 Hz (module doc, "the window"); 0: every
      cycle.
    - ``rest_bias_window_s`` = 5 s: the gyro's rest bias is the mean of the last 5 s at
      rest (σ of the mean 0.014 °/s/√Hz / √5 s = 0.006 °/s; the bias walks far less in 5 s).
    """

    odometry: str = "maps"
    fix_latency_s: float = 0.01
    fix_sigma_mm: float = 3.0
    fix_sigma_deg: float = 1.5
    restart_outliers: int = 3
    restart_agree_mm: float = 100.0
    restart_agree_deg: float = 10.0
    rest_bias_window_s: float = 5.0
    step_s: float = 0.05
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    kinematics: KinematicOdometryConfig = field(default_factory=KinematicOdometryConfig)

    def __post_init__(self) -> None:
        if self.odometry not in ODOMETRY_SOURCES:
            raise ConfigError("odometry", self.odometry,
                              f"one of {', '.join(ODOMETRY_SOURCES)}")
        for name, low, high in (("fix_latency_s", 0.0, 10.0), ("fix_sigma_mm", 0.01, 1e4),
                                ("fix_sigma_deg", 0.001, 180.0),
                                ("restart_agree_mm", 1.0, 1e4), ("restart_agree_deg", 0.1, 180.0),
                                ("rest_bias_window_s", 0.1, 600.0), ("step_s", 0.0, 1.0)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (
                    math.isfinite(v) and low <= v <= high):
                raise ConfigError(name, v, f"a number in [{low:g}, {high:g}]")
        n = self.restart_outliers
        if isinstance(n, bool) or not isinstance(n, int) or not 2 <= n <= 100:
            raise ConfigError("restart_outliers", n, "an integer in [2, 100]")


@dataclass(frozen=True)
class CycleInputs:
    """What one cycle hands the estimate: the joints the drives report (rad), the gyro's
    mean rate over the cycle in the sensor's axes (rad/s; None when no fresh reading came),
    and the gait that ran (None: standing) with its parameter."""

    q_rad: FloatArray
    gyro_rad_s: FloatArray | None
    gait: str | None = None
    param: float = 0.0
    #: the gait was blending in from a hold, another gait or the straight body (not a
    #: retune of its parameter, which keeps the shape)
    blending: bool = False


def _quat_matrix(q: tuple[float, float, float, float]) -> FloatArray:
    """The rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = q
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


class _Window:
    """What the cycles since the filter's last step gave (module doc, "the window")."""

    def __init__(self, t0: float, q0: FloatArray) -> None:
        self.t0 = t0
        self.q0 = q0
        self.q_last = q0
        self.still = True  # no joint moved two encoder counts from one cycle to the next
        self.bad_joints = False
        self.gyro_ok = True  # a reading every cycle
        self.gyro_sum = [0.0, 0.0, 0.0]  # ∫ω dt in the link's axes (the rest bias learnt)
        self.gyro_dt = 0.0
        #: the link's own rotation over the window from the gyro, a unit quaternion (w, x, y, z)
        self.quat = (1.0, 0.0, 0.0, 0.0)
        self.moving = False  # a gait ran in some cycle
        self.blending = False  # ... blending in, in some cycle
        #: each gait that ran: (its time, ∫ parameter dt)
        self.gaits: dict[str, tuple[float, float]] = {}
        self.maps = (0.0, 0.0, 0.0)  # the maps' increment composed over the window
        self.maps_mm = 0.0


class OnboardEstimator:
    """The pose estimate the daemon tracks (module doc). :meth:`step` once a cycle,
    :meth:`offer_fix` for each absolute fix; read :attr:`pose_mm_deg` (None: none yet)."""

    def __init__(self, robot: Robot, maps: GaitMaps, config: OnboardConfig | None = None
                 ) -> None:
        self.robot = robot
        self.maps = maps
        self.config = config or OnboardConfig()
        c = self.config
        self._imu = robot.imu
        self._to_link = None if robot.imu is None else robot.imu.rotation
        #: its rows as floats, or None where the sensor's axes are the link's
        self._to_link_rows = (None if self._to_link is None
                              or np.array_equal(self._to_link, np.eye(3))
                              else self._to_link.tolist())
        self._odo = KinematicOdometry(robot, c.kinematics)
        #: joints that moved less than two encoder counts in a cycle are still
        self._still_rad = 2.0 * 2.0 * math.pi / robot.counts_per_rev
        self._fix_cov = np.diag([c.fix_sigma_mm ** 2, c.fix_sigma_mm ** 2,
                                 (c.fix_sigma_deg * _DEG) ** 2])
        self._filter: Estimator | None = None
        self.confirmed = False
        self._last_t: float | None = None
        self._win = _Window(0.0, np.zeros(robot.joint_count))
        self._waiting: list[tuple[float, float, float, float]] = []
        self._link_rot: FloatArray | None = None
        self._rest: deque[FloatArray] = deque()
        self._rest_bias = np.zeros(3)
        self._rest_bias_f: tuple[float, ...] = (0.0, 0.0, 0.0)
        self._rest_sum = np.zeros(3)
        self._refused: deque[tuple[float, float, float, float]] = deque(maxlen=c.restart_outliers)
        self._counts: dict[str, int] = {}
        self.restarts = 0
        #: how far the last re-start moved the estimate: (mm, deg)
        self.last_restart_jump: tuple[float, float] | None = None
        self.fixes_accepted = 0
        self.last_fix: FixOutcome | None = None

    # -- the cycle ----------------------------------------------------------------------
    def step(self, t_s: float, inputs: CycleInputs) -> tuple[FixOutcome, ...]:
        """Take this cycle's inputs; every ``step_s`` the filter steps to ``t_s`` (module
        doc, "the window"). Returns what became of fixes that waited for this step.

        A gathering cycle works on floats (tens of µs): the joints checked and compared,
        the gyro's rotation multiplied into a quaternion, the gait's time added up; the
        maps are evaluated once a window, at the window's mean parameter."""
        if self._last_t is None:  # the first cycle: the window opens here
            self._last_t = t_s
            self._open_window(t_s, np.asarray(inputs.q_rad, dtype=float), first=True)
            return ()
        dt = t_s - self._last_t
        if not dt > 0.0:
            self._count("step.stamp_not_increasing")
            return ()
        self._last_t = t_s
        q = np.asarray(inputs.q_rad, dtype=float)
        w = self._win
        if q.shape != w.q0.shape or not np.isfinite(q).all():
            self._count("odometry.malformed")
            w.bad_joints = True
        else:
            if w.still and float(np.abs(q - w.q_last).max()) > self._still_rad:
                w.still = False
            w.q_last = q
        g = inputs.gyro_rad_s
        if g is None or self._to_link is None:
            w.gyro_ok = False
        else:
            self._add_gyro(w, g, dt)
        if inputs.gait is not None:
            w.moving = True
            w.blending = w.blending or inputs.blending
            t_sum, p_sum = w.gaits.get(inputs.gait, (0.0, 0.0))
            w.gaits[inputs.gait] = (t_sum + dt, p_sum + float(inputs.param) * dt)
        if t_s - w.t0 < self.config.step_s - 1e-9:
            return ()
        return self._close_window(t_s, q)

    def _add_gyro(self, w: _Window, g: object, dt: float) -> None:
        """The link's rotation over the cycle (its rest bias off) onto the window's."""
        try:
            gx, gy, gz = (float(v) for v in np.asarray(g, dtype=float).reshape(3))
        except (TypeError, ValueError):
            gx = gy = gz = math.nan
        if not (math.isfinite(gx) and math.isfinite(gy) and math.isfinite(gz)):
            self._count("gyro.not_finite")
            w.gyro_ok = False
            return
        r = self._to_link_rows
        if r is not None:  # sensor axes → link axes
            gx, gy, gz = (r[0][0] * gx + r[0][1] * gy + r[0][2] * gz,
                          r[1][0] * gx + r[1][1] * gy + r[1][2] * gz,
                          r[2][0] * gx + r[2][1] * gy + r[2][2] * gz)
        w.gyro_sum[0] += gx * dt
        w.gyro_sum[1] += gy * dt
        w.gyro_sum[2] += gz * dt
        w.gyro_dt += dt
        b = self._rest_bias_f
        ax, ay, az = (gx - b[0]) * dt, (gy - b[1]) * dt, (gz - b[2]) * dt
        # q ← q ⊗ exp(½·a): the exact quaternion of a rotation by |a| about a
        ang = math.sqrt(ax * ax + ay * ay + az * az)
        if ang < 1e-12:
            return
        half = 0.5 * ang
        k = math.sin(half) / ang
        bw, bx, by, bz = math.cos(half), ax * k, ay * k, az * k
        qw, qx, qy, qz = w.quat
        w.quat = (qw * bw - qx * bx - qy * by - qz * bz,
                  qw * bx + qx * bw + qy * bz - qz * by,
                  qw * by - qx * bz + qy * bw + qz * bx,
                  qw * bz + qx * by - qy * bx + qz * bw)

    def _open_window(self, t_s: float, q: FloatArray, first: bool = False) -> None:
        if first:
            try:
                self._odo.step(q)
            except ValueError:
                self._odo.reset()
            pts = self._odo.points
            self._link_rot = (None if pts is None or self._imu is None
                              else pts.link_rotations[self._imu.link])
        self._win = _Window(t_s, q)

    def _maps_increment(self, w: _Window) -> None:
        """The maps' increment over the window: each gait that ran, for the time it ran, at
        its mean parameter over that time (the parameter changes slowly against 50 ms)."""
        for gait, (t_sum, p_sum) in w.gaits.items():
            m = self._map_of(gait)
            assert m is not None  # _on_maps said so
            o = Odometry.from_body_velocity(body_velocity(m, p_sum / t_sum), t_sum)
            c, s = math.cos(w.maps[2]), math.sin(w.maps[2])
            w.maps = (w.maps[0] + c * o.dx_mm - s * o.dy_mm,
                      w.maps[1] + s * o.dx_mm + c * o.dy_mm, w.maps[2] + o.dtheta_rad)
            w.maps_mm += math.hypot(o.dx_mm, o.dy_mm)

    def _close_window(self, t_s: float, q: FloatArray) -> tuple[FixOutcome, ...]:
        w = self._win
        span = t_s - w.t0
        on_maps = self._on_maps(w)
        inc = None
        rot_before = self._link_rot
        rot_now = None
        if w.bad_joints:
            self._odo.reset()
        else:
            # while a gait runs with maps, the translation is theirs: the chain is only laid
            # down, for the IMU link's rotation
            try:
                inc = self._odo.step(q, fit=not on_maps)
            except ValueError:  # a degenerate chain (a bad reading): no increment
                self._odo.reset()
            pts = self._odo.points
            if pts is not None and self._imu is not None:
                rot_now = pts.link_rotations[self._imu.link]
        self._link_rot = rot_now
        w_body = None
        if (w.gyro_ok and w.gyro_dt > 0.0 and rot_before is not None
                and rot_now is not None):
            if not w.moving and w.still:
                self._learn_rest_bias(np.array(w.gyro_sum) / w.gyro_dt, span)
            w_body = body_turn_of(rot_before, rot_now, _quat_matrix(w.quat)) / span
        if on_maps:
            self._maps_increment(w)
        odometry = self._odometry(w, inc, w_body is not None, on_maps)
        self._open_window(t_s, q)
        f = self._filter
        if f is None:
            return ()
        for r in f.step(t_s, odometry, w_body):
            self._count(r.key)
        waiting, self._waiting = self._waiting, []
        return tuple(o for o in (self._apply_fix(*fx) for fx in waiting) if o is not None)

    def _learn_rest_bias(self, gyro_link: FloatArray, span: float) -> None:
        self._rest.append(gyro_link)
        self._rest_sum = self._rest_sum + gyro_link
        keep = max(round(self.config.rest_bias_window_s / span), 1)
        while len(self._rest) > keep:
            self._rest_sum = self._rest_sum - self._rest.popleft()
        self._rest_bias = self._rest_sum / len(self._rest)
        self._rest_bias_f = tuple(float(v) for v in self._rest_bias)

    def _map_of(self, gait: str) -> ControlToActionMap | None:
        """The gait's map, when the maps have one and the odometry is the maps' (a turning
        gait's too: in the alcove, CMU's turn-in-place on its map ran clear, on its joints'
        increments it touched the wall)."""
        if self.config.odometry != "maps" or gait not in self.maps.gaits:
            return None
        return self.maps.for_gait(gait)

    def _on_maps(self, w: _Window) -> bool:
        """Whether the maps carry the window's translation: a gait ran, none blended in, and
        each that ran has a map. Otherwise the joints' increment does: standing; no gait
        while the joints move (coming to rest) or a gait blending in — the shape changes
        with the contacts where they are, and the maps know only the steady crawl; a gait
        without maps."""
        return (w.moving and not w.blending
                and all(self._map_of(g) is not None for g in w.gaits))

    def _odometry(self, w: _Window, kin: Increment | None, gyro: bool,
                  on_maps: bool) -> Odometry | None:
        if not w.moving and w.still:  # standing: the joints' increment, heading and all
            return None if kin is None else Odometry(kin.dx_mm, kin.dy_mm, kin.dtheta_rad,
                                                     kin.cov)
        if on_maps:
            dx, dy, dth = w.maps
            vt = self.config.estimator.odom_sigma_mm_per_sqrt_m ** 2 * w.maps_mm / 1000.0
            if not gyro:
                return Odometry(dx, dy, dth)  # the drift figures' covariance, heading too
            return Odometry(dx, dy, dth, ((vt, 0.0, 0.0), (0.0, vt, 0.0), (0.0, 0.0, math.inf)))
        if kin is None:
            return None
        if not gyro:
            return Odometry(kin.dx_mm, kin.dy_mm, kin.dtheta_rad, None)
        cov = np.array(kin.cov, dtype=float)
        cov[2, :] = cov[:, 2] = 0.0
        cov[2, 2] = math.inf
        return Odometry(kin.dx_mm, kin.dy_mm, kin.dtheta_rad, cov)

    # -- fixes --------------------------------------------------------------------------
    def offer_fix(self, pose_mm_deg: tuple[float, float, float], arrived_s: float
                  ) -> FixOutcome | None:
        """A fix that arrived at ``arrived_s`` (the daemon's clock). None: it started (or
        re-started) the estimate, or it is newer than the filter's last step and waits for
        the next (its outcome is then returned by that :meth:`step`); else what the filter
        did with it."""
        x, y, th_deg = (float(v) for v in pose_mm_deg)
        t = arrived_s - self.config.fix_latency_s
        if not all(math.isfinite(v) for v in (x, y, th_deg, t)):
            self._count("fix.not_finite")
            return None
        f = self._filter
        if f is None:
            self._start(x, y, th_deg, t)
            return None
        if t > f.stamp_s:  # taken after the filter's last step: applied after the next
            self._waiting.append((x, y, th_deg, t))
            del self._waiting[:-8]
            return None
        return self._apply_fix(x, y, th_deg, t)

    def _apply_fix(self, x: float, y: float, th_deg: float, t: float) -> FixOutcome | None:
        f = self._filter
        if f is None:
            return None
        out = f.fix(Fix(x, y, math.radians(th_deg), self._fix_cov, min(t, f.stamp_s)))
        self.last_fix = out
        if out.accepted:
            self.fixes_accepted += 1
            self.confirmed = True
            self._refused.clear()
            return out
        assert out.refused is not None
        self._count(out.refused.key)
        if out.refused.reason.name == "OUTLIER":
            self._refused.append((t, x, y, th_deg))
            if self._agree():
                self.restarts += 1
                ox, oy, oth = f.pose_mm_deg()
                self.last_restart_jump = (math.hypot(x - ox, y - oy),
                                          abs((th_deg - oth + 180.0) % 360.0 - 180.0))
                self._start(x, y, th_deg, t)
        return out

    def _agree(self) -> bool:
        c = self.config
        if len(self._refused) < c.restart_outliers:
            return False
        tn, xn, yn, thn = self._refused[-1]
        e = c.estimator
        for t, x, y, th in list(self._refused)[:-1]:
            gap = tn - t
            reach = c.restart_agree_mm + e.missing_odometry_speed_mm_s * gap
            if math.hypot(x - xn, y - yn) > reach:
                return False
            turn = abs((th - thn + 180.0) % 360.0 - 180.0)
            if turn > c.restart_agree_deg + math.degrees(e.missing_turn_rate_rad_s) * gap:
                return False
        return True

    def _start(self, x: float, y: float, th_deg: float, t: float) -> None:
        ecfg = self.config.estimator
        cov0 = np.diag([self._fix_cov[0, 0], self._fix_cov[1, 1], self._fix_cov[2, 2],
                        ecfg.gyro_bias_sigma_rad_s ** 2])
        # the filter's first stamp: the window's start at the latest (it steps next at the
        # window's end)
        t = min(t, self._win.t0) if self._last_t is not None else t
        self._filter = Estimator(ecfg, [x, y, math.radians(th_deg), 0.0], cov0, t)
        self._waiting = []
        self.confirmed = False
        self._refused.clear()

    def restart(self) -> None:
        """Drop the estimate: the next fix starts a new one (the robot may have been moved)."""
        self._filter = None
        self._waiting = []
        self.confirmed = False
        self._refused.clear()

    # -- what the daemon reads ----------------------------------------------------------
    @property
    def started(self) -> bool:
        return self._filter is not None

    @property
    def estimator(self) -> Estimator | None:
        return self._filter

    def pose_mm_deg(self) -> tuple[float, float, float] | None:
        """The estimate (mm, mm, deg), or None before a fix started one."""
        return None if self._filter is None else self._filter.pose_mm_deg()

    @property
    def position_2sigma_mm(self) -> float:
        return math.inf if self._filter is None else self._filter.position_2sigma_mm

    @property
    def heading_2sigma_deg(self) -> float:
        return math.inf if self._filter is None else self._filter.heading_2sigma_deg

    def ellipse(self) -> Ellipse | None:
        return None if self._filter is None else self._filter.ellipse(2.0)

    @property
    def refusal_counts(self) -> dict[str, int]:
        """Refused inputs by ``source.reason`` since the start (every estimate's)."""
        return dict(self._counts)

    def _count(self, key: str) -> None:
        self._counts[key] = self._counts.get(key, 0) + 1
