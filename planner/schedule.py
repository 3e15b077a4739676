"""The fleet's schedule: every issued plan's body over time, and the check of a new one.

Prioritised planning, first come first served, as open-RMF's traffic schedule does: a plan
is checked against every plan issued before it (and every robot's idle body), never the
other way round; where it would meet one, it is delayed by a wait at its start — a
``hold`` waypoint (:data:`gaits.names.Gait.HOLD`) at the start pose — by the shortest
delay that clears every other body, at most ``max_delay_s``; past that it is refused
(:class:`ScheduleConflict`, naming the robot, the time and the place), and the caller may
route round (plan again with that robot's body blocked) or give up.

Why a wait at the start and not at a waypoint: the robot is at its start already and the
schedule holds it there (its idle body, or the end of its last plan), so a wait there
occupies no place that is not occupied now; a wait at a waypoint would park the body
where the plans issued before it were told it would only pass. One number (the delay) is
searched, and the search is exact on the time grid (below).

**Bodies.** A robot at pose (x, y, θ) is its body's axis, a segment of the body's length
L along the heading, and its half width W/2 — the capsule holds the robot's link
rectangles whenever the body is straight, and a Turn-in-Place body, bent by up to Ā, is
widened by |Ā|. Each body is widened further by the robots' tracking error (the p99
cross-track error the robots show, ``tracking_error_mm``: ``config/fleet.toml``'s
``tracking_error_p99_mm``), and two bodies must keep ``margin_mm`` between them beyond
that: the axes of robots a and b must stay ``W_a/2 + W_b/2 + e_a + e_b + margin`` apart
(e: tracking error plus the bend) at every instant.

**Time.** Poses are the plan's waypoints interpolated linearly (as the planner's checks
do), sampled every ``step_s`` on one grid for all robots. A sample checks an instant; in
between, a body point moves at most the plan's largest per-step motion (|Δcentre| +
L/2·|Δθ|, measured on each plan, at most ``sample_bound_mm``, else the plan is refused), and
that bound of both robots is added to the clearance — so the clearance holds at every
instant, not only at the samples. A delay is a whole number of steps.

**Idle robots.** Before its plan starts a robot is at its start pose; after it ends, at
its final pose, until its next plan replaces it (its last body stays). A robot without a
plan is placed at its current pose (:meth:`FleetSchedule.place`).

Pure: no clock, no bus; times are the caller's clock (s), poses (mm, mm, deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from gaits.errors import ConfigError
from gaits.names import Gait
from gaits.robot import Robot
from planner.errors import PlanningError
from planner.plan import Plan, Waypoint

Pose = tuple[float, float, float]


@dataclass(frozen=True)
class ScheduleSettings:
    """The schedule's numbers (module doc).

    - ``tracking_error_mm``: how far a robot strays from its plan (p99); read from
      ``config/fleet.toml`` (:func:`snakectl.config.load_fleet_settings`), never typed in.
    - ``margin_mm`` 100 mm: the clearance kept between two robots' widened bodies.
    - ``step_s`` 0.25 s: the time grid (a crawl at 36 mm/s moves 9 mm a step).
    - ``sample_bound_mm``: the most a body point may move between two samples; default a
      quarter of the margin.
    - ``max_delay_s`` 900 s: the longest wait at the start before the plan is refused.
    - ``behind_allowance_mm``: how far from its expected pose a robot may be before it is
      reported behind; default the tracking error plus half the margin.
    """

    tracking_error_mm: float
    margin_mm: float = 100.0
    step_s: float = 0.25
    sample_bound_mm: float | None = None
    max_delay_s: float = 900.0
    behind_allowance_mm: float | None = None

    def __post_init__(self) -> None:
        for name, lo, hi in (("tracking_error_mm", 0.0, 1e4), ("margin_mm", 0.0, 1e4),
                             ("step_s", 1e-3, 60.0), ("max_delay_s", 0.0, 1e6)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not lo <= v <= hi:
                raise ConfigError(name, v, f"must be a number in [{lo:g}, {hi:g}]")
        for name in ("sample_bound_mm", "behind_allowance_mm"):
            v = getattr(self, name)
            if v is not None and (not isinstance(v, int | float) or not 0 < v <= 1e4):
                raise ConfigError(name, v, "must be a number in (0, 1e4] or unset")

    @property
    def bound_mm(self) -> float:
        return self.sample_bound_mm or max(self.margin_mm / 4.0, 1.0)

    @property
    def allowance_mm(self) -> float:
        return self.behind_allowance_mm or self.tracking_error_mm + self.margin_mm / 2.0


class ScheduleConflict(PlanningError):
    """A plan that no wait of at most ``max_delay_s`` clears: it meets ``other``'s body at
    ``t_s`` near ``where_mm``; ``parked`` when ``other`` is idle there for good (its last
    pose, or no plan), so that only a route round it can clear it."""

    def __init__(self, robot: str, other: str, t_s: float, where_mm: tuple[float, float],
                 why: str, parked: bool) -> None:
        self.robot, self.other, self.t_s, self.where_mm = robot, other, t_s, where_mm
        self.parked = parked
        super().__init__(f"{robot}'s plan meets {other}'s body near ({where_mm[0]:.0f}, "
                         f"{where_mm[1]:.0f}) mm at t = {t_s:.1f} s: {why}")


@dataclass(frozen=True)
class BodyFootprint:
    """A robot's body at one instant: the axis' centre and heading, its length, and the
    radius round the axis it may occupy (half its width plus its widening)."""

    robot: str
    x_mm: float
    y_mm: float
    theta_deg: float
    length_mm: float
    radius_mm: float


@dataclass(frozen=True)
class Behind:
    """A robot further from its expected pose than the allowance: how far, and how late
    (the time since the plan was where the robot is)."""

    robot: str
    t_s: float
    distance_mm: float
    lag_s: float
    expected: Pose


@dataclass(frozen=True)
class Held:
    """A robot held for a late one: from ``start_time_s`` it follows ``plan`` (the rest of
    its plan from where the schedule has it then, with a wait of ``wait_s`` first); or,
    with ``plan`` None, a robot that no wait clears (``reason``)."""

    robot: str
    plan: Plan | None
    start_time_s: float
    wait_s: float
    reason: str = ""


@dataclass
class _Entry:
    robot: str
    order: int
    length_mm: float
    half_width_mm: float
    t: np.ndarray  # absolute times of the waypoints
    pose: np.ndarray  # (N, 3) x, y, θ
    bend: np.ndarray  # (N,) widening of the step ending at each waypoint (|Ā| on tip steps)
    step_mm: float  # the largest motion of a body point between samples
    body: Robot
    plan: Plan | None = None
    start_s: float = 0.0

    def at(self, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(poses (n, 3), bend (n,)) at ``times`` (clamped: idle before and after)."""
        times = np.asarray(times, dtype=float)
        p = np.stack([np.interp(times, self.t, self.pose[:, c]) for c in range(3)], axis=1)
        idx = np.clip(np.searchsorted(self.t, times, side="left"), 0, len(self.t) - 1)
        return p, self.bend[idx]

    @property
    def end_s(self) -> float:
        return float(self.t[-1])


@dataclass
class FleetSchedule:
    """The fleet's schedule (module doc). ``robot``: the body used for a robot issued or
    placed without its own."""

    robot: Robot
    settings: ScheduleSettings
    _entries: dict[str, _Entry] = field(default_factory=dict)
    _order: int = 0

    # ------------------------------------------------------------------ what is held
    @property
    def robots(self) -> tuple[str, ...]:
        """The robots in the schedule, in the order their bodies were put in it."""
        return tuple(sorted(self._entries, key=lambda n: self._entries[n].order))

    def plan_of(self, robot: str) -> tuple[Plan, float] | None:
        """The plan issued to ``robot`` last and its start time (None: placed, no plan)."""
        e = self._entries.get(robot)
        return None if e is None or e.plan is None else (e.plan, e.start_s)

    def expected_pose(self, robot: str, t_s: float) -> Pose:
        """Where the schedule has ``robot`` at ``t_s``.

        Raises:
            KeyError: a robot not in the schedule.
        """
        p, _ = self._entries[robot].at(np.array([t_s]))
        return (float(p[0, 0]), float(p[0, 1]), float(p[0, 2]))

    def footprints(self, t_s: float) -> dict[str, BodyFootprint]:
        """Every robot's widened body at ``t_s`` (what a new plan must keep clear of)."""
        out = {}
        for name, e in self._entries.items():
            p, bend = e.at(np.array([t_s]))
            out[name] = BodyFootprint(name, float(p[0, 0]), float(p[0, 1]), float(p[0, 2]),
                                      e.length_mm, e.half_width_mm + self._widen(e)
                                      + float(bend[0]))
        return out

    def _widen(self, e: _Entry) -> float:
        return self.settings.tracking_error_mm + e.step_mm

    # ------------------------------------------------------------------ changes
    def place(self, robot: str, pose: Pose, body: Robot | None = None) -> None:
        """``robot`` has no plan: its body occupies ``pose`` for good (replacing its last)."""
        b = body or self.robot
        self._entries[robot] = self._entry(robot, b, np.array([0.0]), np.array([pose], float),
                                           np.zeros(1), None, 0.0)

    def remove(self, robot: str) -> None:
        """Take ``robot`` out (it left the fleet); nothing if it is not in."""
        self._entries.pop(robot, None)

    def issue(self, robot: str, plan: Plan, start_time_s: float,
              body: Robot | None = None) -> Plan:
        """Check ``plan`` of ``robot`` (its waypoint 0 at ``start_time_s``) against every
        other robot's body and put it in the schedule, replacing the robot's last; returns
        the plan as issued: unchanged where it is clear, else with a wait at its start (a
        ``hold`` waypoint) and every later waypoint later by the wait.

        Raises:
            ScheduleConflict: no wait of at most ``max_delay_s`` clears it (nothing is
                changed).
            PlanningError: a plan that moves a body point more than ``sample_bound_mm``
                between two samples (lower ``step_s``).
        """
        delay = self.delay_for(robot, plan, start_time_s, body)
        issued = with_wait(plan, delay)
        entry = self._plan_entry(robot, issued, start_time_s, body)
        entry.order = self._order = self._order + 1  # a new plan goes last in the order
        self._entries[robot] = entry
        return issued

    def delay_for(self, robot: str, plan: Plan, start_time_s: float,
                  body: Robot | None = None) -> float:
        """The shortest wait at the start (s, a whole number of steps) that clears every
        other robot's body; changes nothing.

        Raises:
            ScheduleConflict, PlanningError: as :meth:`issue`.
        """
        s = self.settings
        mine = self._plan_entry(robot, plan, start_time_s, body)
        n_delay = math.floor(s.max_delay_s / s.step_s + 1e-9)
        k_n = math.ceil((mine.end_s - start_time_s) / s.step_s - 1e-9)
        own, own_bend = mine.at(start_time_s + np.arange(k_n + 1) * s.step_s)
        allowed = np.ones(n_delay + 1, dtype=bool)
        worst: tuple[int, str, int, bool] | None = None  # (first allowed, robot, k, parked)
        for other in self.robots:
            if other == robot:
                continue
            e = self._entries[other]
            forbid, k_meet, parked = self._forbidden(mine, own, own_bend, k_n, e,
                                                     start_time_s, n_delay)
            if forbid.any():
                first = int(np.argmin(forbid)) if not forbid.all() else n_delay + 1
                if worst is None or first > worst[0]:
                    worst = (first, other, k_meet, parked)
            allowed &= ~forbid
        if allowed.any():
            return float(int(np.argmax(allowed)) * s.step_s)
        assert worst is not None  # some robot forbade every delay
        _, other, k, parked = worst
        raise ScheduleConflict(
            robot, other, start_time_s + k * s.step_s, (float(own[k, 0]), float(own[k, 1])),
            f"no wait of at most {s.max_delay_s:g} s at its start clears it"
            + (f" ({other} stays there: route round it)" if parked else ""), parked)

    def _forbidden(self, mine: _Entry, own: np.ndarray, own_bend: np.ndarray, k_n: int,
                   e: _Entry, start_s: float, n_delay: int) -> tuple[np.ndarray, int, bool]:
        """The delays (in steps, 0…n_delay) at which ``mine`` meets ``e``'s body, the sample
        of the first meeting without a delay, and whether ``e`` meets it parked."""
        s = self.settings
        m_n = max(math.ceil((e.end_s - start_s) / s.step_s - 1e-9), 0)
        q, q_bend = e.at(start_s + np.arange(m_n + 1) * s.step_s)
        # a closeness that exists now is not a meeting: within the clearance, the two may
        # not come closer than they are at the start
        now = float(segment_distance(_ends(own[:1], mine.length_mm),
                                     _ends(q[:1], e.length_mm))[0])
        clear = min(self._clearance(mine, e), now - 1e-6)
        bad_k, bad_m = _meeting(own, own_bend, q, q_bend, clear, mine.length_mm, e.length_mm)
        forbid = np.zeros(n_delay + 1, dtype=bool)
        if bad_k.size == 0:
            return forbid, 0, False
        # mine at its sample k at grid time δ + k; e at its sample m (its last for m ≥ m_n)
        tail = bad_m == m_n
        d = bad_m[~tail] - bad_k[~tail]
        forbid[d[(d >= 0) & (d <= n_delay)]] = True
        if tail.any():  # δ + k ≥ m_n meets e parked: every δ ≥ m_n − k
            forbid[max(m_n - int(bad_k[tail].max()), 0):] = True
        end = bad_k == k_n  # my last pose, held from δ + k_n on: every δ ≤ m − k_n
        if end.any():
            forbid[:max(int(bad_m[end].max()) - k_n + 1, 0)] = True
        start = bad_k == 0  # waiting at my start until δ: every δ > m
        if start.any():
            forbid[int(bad_m[start].min()) + 1:] = True
        parked = bool(tail.any() or e.plan is None)
        return forbid, int(bad_k.min()), parked

    # ------------------------------------------------------------------ progress
    def behind(self, robot: str, t_s: float, pose: Pose) -> Behind | None:
        """``robot`` seen at ``pose`` at ``t_s``: a :class:`Behind` when it is further than
        the allowance from where the schedule has it (its lag: how long ago its plan was
        nearest to where it is), else None. A robot without a plan is never behind."""
        e = self._entries.get(robot)
        if e is None or e.plan is None:
            return None
        exp = self.expected_pose(robot, t_s)
        dist = math.hypot(pose[0] - exp[0], pose[1] - exp[1])
        if dist <= self.settings.allowance_mm:
            return None
        step = self.settings.step_s
        ts = np.arange(e.t[0], min(t_s, e.end_s) + step, step)
        p, _ = e.at(ts)
        near = int(np.argmin(np.hypot(p[:, 0] - pose[0], p[:, 1] - pose[1])))
        return Behind(robot, t_s, dist, max(t_s - float(ts[near]), 0.0), exp)

    def hold_behind(self, late: str, t_s: float, lag_s: float, takeover_s: float = 5.0
                    ) -> list[Held]:
        """``late`` is ``lag_s`` behind its plan at ``t_s``: its body is moved ``lag_s``
        later in the schedule (it keeps its place in the order and its route), and every
        robot issued after it whose plan now meets it is held: from ``t_s + takeover_s``
        (when a new plan can have reached its daemon and taken over) it waits where the
        schedule has it then, as long as it must to clear every other body, then goes on
        with the rest of its plan. Returns the robots held (their new plans are in the
        schedule); one that no wait of at most ``max_delay_s`` clears is listed with no plan
        and left as it was."""
        e = self._entries.get(late)
        if e is None or e.plan is None or lag_s <= 0.0:
            return []
        e.t = e.t + lag_s
        e.start_s += lag_s
        t0 = t_s + takeover_s
        out = []
        for other in self.robots:
            o = self._entries[other]
            if other == late or o.plan is None or o.order < e.order or o.end_s <= t0:
                continue
            rest = self._rest(o, t0)
            try:
                wait = self.delay_for(other, rest, t0, o.body)
            except ScheduleConflict as exc:
                out.append(Held(other, None, t0, 0.0, str(exc)))
                continue
            if wait > 0.0:
                issued = with_wait(rest, wait)
                self._entries[other] = self._plan_entry(other, issued, t0, o.body)
                out.append(Held(other, issued, t0, wait))
        return out

    def _rest(self, e: _Entry, t0: float) -> Plan:
        """What is left of ``e``'s plan from ``t0``: its pose then, and the later waypoints
        (plan time 0 at ``t0``)."""
        assert e.plan is not None
        w = e.plan.waypoints
        p, _ = e.at(np.array([t0]))
        later = [i for i in range(len(w)) if e.t[i] > t0]
        first = Waypoint(0.0, float(p[0, 0]), float(p[0, 1]), float(p[0, 2]),
                         w[later[0]].gait if later else w[-1].gait, 0.0)
        rest = tuple(Waypoint(float(e.t[i] - t0), w[i].x_mm, w[i].y_mm, w[i].theta_deg,
                              w[i].gait, w[i].param) for i in later)
        return Plan(e.plan.robot, e.plan.created, e.plan.map, (first, *rest), e.plan.version)

    # ------------------------------------------------------------------ the parts
    def _clearance(self, a: _Entry, b: _Entry) -> float:
        return (a.half_width_mm + b.half_width_mm + self._widen(a) + self._widen(b)
                + self.settings.margin_mm)

    def _plan_entry(self, robot: str, plan: Plan, start_time_s: float,
                    body: Robot | None) -> _Entry:
        w = plan.waypoints
        t = np.array([p.t_s for p in w], dtype=float)
        t = t - t[0] + start_time_s
        pose = np.array([(p.x_mm, p.y_mm, p.theta_deg) for p in w], dtype=float)
        bend = np.array([abs(p.param) if p.gait == Gait.TIP and i else 0.0
                         for i, p in enumerate(w)], dtype=float)
        return self._entry(robot, body or self.robot, t, pose, bend, plan, start_time_s)

    def _entry(self, robot: str, body: Robot, t: np.ndarray, pose: np.ndarray,
               bend: np.ndarray, plan: Plan | None, start_s: float) -> _Entry:
        s = self.settings
        half_l = body.body_length_mm / 2.0
        step_mm = 0.0
        if len(t) > 1:
            ts = np.arange(t[0], t[-1] + s.step_s, s.step_s)
            p = np.stack([np.interp(ts, t, pose[:, c]) for c in range(3)], axis=1)
            moves = (np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1]))
                     + half_l * np.radians(np.abs(np.diff(p[:, 2]))))
            step_mm = float(moves.max(initial=0.0))
        if step_mm > s.bound_mm:
            raise PlanningError(f"{robot}'s plan moves a body point {step_mm:.1f} mm in one "
                                f"{s.step_s:g} s step: more than the schedule's bound "
                                f"{s.bound_mm:g} mm (lower step_s)")
        if robot in self._entries:
            order = self._entries[robot].order
        else:
            order = self._order = self._order + 1
        return _Entry(robot, order, body.body_length_mm, body.body_width_mm / 2.0, t, pose,
                      bend, step_mm, body, plan, start_s)


def with_wait(plan: Plan, wait_s: float) -> Plan:
    """``plan`` with a wait of ``wait_s`` at its start pose (a ``hold`` waypoint) and every
    later waypoint ``wait_s`` later; ``plan`` itself when ``wait_s`` is 0."""
    if wait_s <= 0.0:
        return plan
    w = plan.waypoints
    w0 = w[0]
    hold = Waypoint(w0.t_s + wait_s, w0.x_mm, w0.y_mm, w0.theta_deg, Gait.HOLD, 0.0)
    later = tuple(Waypoint(p.t_s + wait_s, p.x_mm, p.y_mm, p.theta_deg, p.gait, p.param)
                  for p in w[1:])
    return Plan(plan.robot, plan.created, plan.map, (w0, hold, *later), plan.version)


def _meeting(a: np.ndarray, a_bend: np.ndarray, b: np.ndarray, b_bend: np.ndarray,
             clearance_mm: float, len_a: float, len_b: float) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (k, m) of samples a[k], b[m] whose axes come closer than the clearance
    (plus both bends): a broad phase on the centres (a k-d tree), then the exact distance
    between the two axis segments."""
    reach = clearance_mm + float(a_bend.max(initial=0.0)) + float(b_bend.max(initial=0.0))
    radius = 0.5 * (len_a + len_b) + reach
    pairs = cKDTree(b[:, :2]).query_ball_point(a[:, :2], r=radius)
    k = np.repeat(np.arange(len(a)), [len(p) for p in pairs])
    if k.size == 0:
        return k, k
    m = np.fromiter((j for p in pairs for j in p), dtype=np.int64, count=k.size)
    d = segment_distance(_ends(a[k], len_a), _ends(b[m], len_b))
    hit = d < clearance_mm + a_bend[k] + b_bend[m]
    order = np.lexsort((k[hit], m[hit]))
    return k[hit][order], m[hit][order]


def _ends(p: np.ndarray, length_mm: float) -> np.ndarray:
    """(n, 2, 2): each pose's axis ends."""
    th = np.radians(p[:, 2])
    h = 0.5 * length_mm * np.stack([np.cos(th), np.sin(th)], axis=1)
    return np.stack([p[:, :2] - h, p[:, :2] + h], axis=1)


def segment_distance(s1: np.ndarray, s2: np.ndarray) -> np.ndarray:
    """Distance between segments s1[i] and s2[i] ((n, 2, 2) arrays of ends): 0 where they
    cross, else the least of the four end-to-segment distances."""
    p, q = s1[:, 0], s1[:, 1]
    r, s = s2[:, 0], s2[:, 1]

    def cross(o: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        out: np.ndarray = ((a[:, 0] - o[:, 0]) * (b[:, 1] - o[:, 1])
                           - (a[:, 1] - o[:, 1]) * (b[:, 0] - o[:, 0]))
        return out

    d1, d2 = cross(r, s, p), cross(r, s, q)
    d3, d4 = cross(p, q, r), cross(p, q, s)
    crossing = (d1 * d2 < 0) & (d3 * d4 < 0)

    def point_seg(x: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        ab = b - a
        u = np.einsum("ij,ij->i", x - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12)
        c = a + np.clip(u, 0.0, 1.0)[:, None] * ab
        out: np.ndarray = np.hypot(*(x - c).T)
        return out

    d = np.minimum.reduce([point_seg(p, r, s), point_seg(q, r, s), point_seg(r, p, q),
                           point_seg(s, p, q)])
    return np.where(crossing, 0.0, d)
