"""The three passes end to end: seed → unicycle MPC → multi-gait refinement → checked plan.

:func:`plan_route` is pure apart from an optional injected ``clock`` (a callable returning
seconds) used only to report how long each pass took. The refined plan is checked pose by pose,
turn by turn and crawl by crawl with :class:`~planner.footprint.BodyChecker`; if pass 2 cut a
corner the body cannot (the paper's MPC knows no obstacles; ours has only a soft term), that
refined plan is not returned:
the colliding stretches are repaired with checked blocks (through the seed path's corners where
the straight line is not clear; ``method = "refined+repair"``). The plan built from the
(line-of-sight simplified) seed path itself with the same Turn-in-Place/Rectilinear blocks is
also checked, and returned instead (``method = "seed"``) when it is faster. A plan that fails
its own check is never returned.

The robot's gaits (:attr:`PlannerConfig.gaits`; the paper's Turn-in-Place and Rectilinear
unless told) are the gaits a plan may name: Rectilinear crawls, and every turn in place is
made by one of the turning gaits of the set, chosen at its spot by the free circle there
(:meth:`BodyChecker.clearance_mm`) against each gait's swept circle
(:class:`planner.refine.TurnChoice`). The seed's turn cost and the MPC's turn-rate bounds
are those of the fastest turning gait of the set.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from gaits.maps import ControlToActionMap, GaitMaps
from gaits.names import TURNING_GAITS, Gait
from gaits.robot import Robot
from planner.errors import PlanningError
from planner.footprint import BodyChecker, Footprint
from planner.mpc import (
    MPCWeights,
    ObstaclePoints,
    UnicycleMPC,
    UnicycleTrajectory,
    arc_step_np,
    seed_reference,
)
from planner.plan import Plan, Waypoint
from planner.refine import (
    SWEPT_RADIUS_MM,
    BlockBuilder,
    RefineConfig,
    Refined,
    TurnChoice,
    from_polyline,
    refine,
    rl_period_s,
    tip_block,
    tip_rl_tip,
    turn_rate_max,
)
from planner.seed import SeedCosts, SeedPath, plan_seed, shortcut
from planner.world import OccupancyGrid


@dataclass(frozen=True)
class PlannerConfig:
    """Every planner setting, with its default and why.

    - ``rl_cycles_per_interval`` N̄^RL = 2 (paper) → T^intvl = N̄^RL/|f^RL|: two periods of
      the crawl the maps were measured at (5 s at the paper's −0.4 Hz).
    - ``speed_slack_fraction`` ε = 10 % of Φ^RL_x: enough for the resampled path's length to be
      matched exactly, small enough that the Rectilinear speed stays what the gait gives.
    - ``goal_tolerance_mm`` 100 mm: how near the goal the plan's last waypoint must end (the
      seed path aims at half of it).
    """

    refine: RefineConfig = field(default_factory=RefineConfig)
    rl_cycles_per_interval: int = 2
    speed_slack_fraction: float = 0.1
    turn_penalty_s: float = 4.0
    goal_tolerance_mm: float = 100.0
    max_repairs: int = 6
    #: extra clearance kept where there is room, for tracking errors; the planner falls back
    #: to none when the route needs it (a plan is then still collision-free, with less slack)
    tracking_margin_mm: float = 60.0
    #: clearance beyond the collision test's own that the MPC's soft obstacle term asks for
    mpc_clearance_mm: float = 50.0
    mpc_weights: MPCWeights = field(default_factory=MPCWeights)
    #: the robot's gaits, which a plan may name: Rectilinear and at least one turning gait
    #: of :data:`gaits.names.TURNING_GAITS`, each with its map (the robot description's
    #: ``gaits``; the paper's pair unless told)
    gaits: tuple[Gait, ...] = (Gait.TIP, Gait.RECTILINEAR)
    #: each turning gait's swept circle, mm (the radius of the smallest circle holding
    #: what a turn sweeps): the comparison's measurements (:data:`~planner.refine.
    #: SWEPT_RADIUS_MM`) for a gait not named here
    swept_radius_mm: tuple[tuple[Gait, float], ...] = ()

    @property
    def turning_gaits(self) -> tuple[Gait, ...]:
        """The turning gaits of :attr:`gaits`, in the order of :data:`TURNING_GAITS`."""
        return tuple(g for g in TURNING_GAITS if g in self.gaits)

    def turn_choice(self, maps: GaitMaps, clearance: Callable[[float, float], float] | None
                    ) -> TurnChoice:
        """How pass 3 picks a turning gait (see :class:`planner.refine.TurnChoice`).

        Raises:
            PlanningError: no Rectilinear or no turning gait in :attr:`gaits`, a gait that
                is neither, or one without a map.
        """
        odd = [str(g) for g in self.gaits if g is not Gait.RECTILINEAR
               and g not in TURNING_GAITS]
        if odd or Gait.RECTILINEAR not in self.gaits or not self.turning_gaits:
            raise PlanningError(
                f"gaits {[str(g) for g in self.gaits]}: the planner needs rectilinear and at "
                "least one turning gait (" + ", ".join(map(str, TURNING_GAITS)) + ")"
                + (f"; {', '.join(odd)} is neither" if odd else ""))
        missing = [str(g) for g in self.gaits if g not in maps.gaits]
        if missing:
            raise PlanningError(f"gaits {', '.join(missing)}: no control-to-action map in the "
                                f"maps ({maps.tip.model}); they hold "
                                + ", ".join(map(str, maps.gaits)))
        radii = {**SWEPT_RADIUS_MM, **dict(self.swept_radius_mm)}
        gaits = self.turning_gaits
        return TurnChoice(gaits, tuple(radii[g] for g in gaits), clearance)

    def interval_s(self, maps: GaitMaps) -> float:
        """T^intvl = N̄^RL · T^RL, the Rectilinear period the plan is timed by
        (:func:`planner.refine.rl_period_s`: the maps' own unless set)."""
        return self.rl_cycles_per_interval * rl_period_s(maps, self.refine)


@dataclass(frozen=True)
class PlanResult:
    plan: Plan
    seed: SeedPath
    unicycle: UnicycleTrajectory
    refined: tuple[Waypoint, ...]
    sharp_runs: tuple[tuple[int, int], ...]
    method: str                       # "refined", "refined+repair", "seed" or "at goal"
    refined_problems: tuple[str, ...]  # collisions of the paper's pass 3 output, if any
    pass_times_s: dict[str, float]
    tracking_margin_mm: float = 0.0    # extra clearance the plan keeps


def _arc_poses(a: Waypoint, b: Waypoint, step_mm: float, half_length_mm: float
               ) -> list[tuple[float, float, float]]:
    """Poses along the constant-curvature arc from a to b (the unicycle's motion)."""
    dth = math.radians(b.theta_deg - a.theta_deg)
    chord = math.hypot(b.x_mm - a.x_mm, b.y_mm - a.y_mm)
    s = chord if abs(dth) < 1e-9 else chord * (dth / 2) / math.sin(dth / 2)
    n = max(2, math.ceil((s + half_length_mm * abs(dth)) / step_mm) + 1)
    p0 = np.array([a.x_mm, a.y_mm, math.radians(a.theta_deg)])
    out = []
    for u in np.linspace(0.0, 1.0, n):
        p = arc_step_np(p0, s, dth, float(u))
        out.append((float(p[0]), float(p[1]), math.degrees(p[2])))
    return out


def _crawl_consistent(a: Waypoint, b: Waypoint, tol_deg: float = 5.0) -> bool:
    """A Rectilinear step moves along an arc: its chord points at the mean of the headings."""
    chord = math.degrees(math.atan2(b.y_mm - a.y_mm, b.x_mm - a.x_mm))
    mean = 0.5 * (a.theta_deg + b.theta_deg)
    return abs((chord - mean + 180.0) % 360.0 - 180.0) <= tol_deg


def collisions(waypoints: tuple[Waypoint, ...] | list[Waypoint], checker: BodyChecker
               ) -> list[tuple[int, str]]:
    """Every collision of a waypoint list — poses, in-place turns and crawls between them — as
    (waypoint index, what); also every crawl that does not move the way the body faces (a
    plan the gaits cannot follow)."""
    problems = []
    for i, w in enumerate(waypoints):
        if not checker.body_free(w.x_mm, w.y_mm, w.theta_deg):
            problems.append((i, f"waypoints[{i}]: body at ({w.x_mm:.0f}, {w.y_mm:.0f}) mm, "
                                f"{w.theta_deg:.1f} deg is not clear"))
            continue
        if i == 0:
            continue
        a = waypoints[i - 1]
        if math.hypot(w.x_mm - a.x_mm, w.y_mm - a.y_mm) < 1e-6:
            if not checker.turn_free(w.x_mm, w.y_mm, a.theta_deg, w.theta_deg):
                problems.append((i, f"waypoints[{i}]: turn in place at ({w.x_mm:.0f}, "
                                    f"{w.y_mm:.0f}) mm sweeps an obstacle"))
        elif w.gait == Gait.RECTILINEAR and not _crawl_consistent(a, w):
            problems.append((i, f"waypoints[{i}]: crawl from ({a.x_mm:.0f}, {a.y_mm:.0f}) to "
                                f"({w.x_mm:.0f}, {w.y_mm:.0f}) mm does not go the way the body "
                                f"faces ({a.theta_deg:.1f} → {w.theta_deg:.1f} deg)"))
        else:
            along = np.array(_arc_poses(a, w, checker.step_mm,
                                        0.5 * checker.footprint.length_mm))
            # the straight body (the L × W footprint) and, while it crawls with κ ≠ 0,
            # the body bent along the gait's reference arc
            if not (checker.poses_free(along)
                    and (w.gait != Gait.RECTILINEAR or w.param == 0.0
                         or checker.poses_free(along, w.param))):
                problems.append((i, f"waypoints[{i}]: crawl from ({a.x_mm:.0f}, "
                                    f"{a.y_mm:.0f}) to ({w.x_mm:.0f}, {w.y_mm:.0f}) mm is not "
                                    "clear"))
    return problems


def check_waypoints(waypoints: tuple[Waypoint, ...] | list[Waypoint], checker: BodyChecker
                    ) -> list[str]:
    """The messages of :func:`collisions`."""
    return [m for _, m in collisions(waypoints, checker)]


def _polyline_s(vertices: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(vertices, axis=0).T))])


def _project(vertices: np.ndarray, s_v: np.ndarray, p: np.ndarray) -> float:
    """Arc length along the polyline of the point nearest to p."""
    best, best_s = math.inf, 0.0
    for a, b, s0 in zip(vertices[:-1], vertices[1:], s_v[:-1], strict=True):
        d = b - a
        L2 = float(d @ d)
        u = 0.0 if L2 == 0 else float(np.clip((p - a) @ d / L2, 0.0, 1.0))
        dist = float(np.hypot(*(a + u * d - p)))
        if dist < best:
            best, best_s = dist, s0 + u * math.sqrt(L2)
    return best_s


def _block_builder(traj: UnicycleTrajectory, vertices: np.ndarray, maps: GaitMaps,
                   cfg: RefineConfig, checker: BodyChecker) -> BlockBuilder:
    """Pass 3's block, checked: the paper's straight TiP–RL–TiP if it is clear, else the same
    blocks through the seed path's corners between g_j and g_k, else None (widen the run)."""
    s_v = _polyline_s(vertices)

    def clear(a: Waypoint, cand: list[Waypoint]) -> bool:
        return not collisions([a, *cand], checker)

    def build(a: Waypoint, j: int, k: int, final: float | None) -> list[Waypoint] | None:
        made = build_with(a, j, k, final, cfg)
        if made is None and not cfg.least_drift:  # the same blocks, turning at least drift
            made = build_with(a, j, k, final, replace(cfg, least_drift=True))
        return made

    def build_with(a: Waypoint, j: int, k: int, final: float | None, cfg: RefineConfig
                   ) -> list[Waypoint] | None:
        gk = traj.poses[k]
        cand = tip_rl_tip(a, float(gk[0]), float(gk[1]), final, maps, cfg)
        if clear(a, cand):
            return cand
        sj = 0.0 if j == 0 else _project(vertices, s_v, np.array([a.x_mm, a.y_mm]))
        sk = s_v[-1] if k == len(traj.poses) - 1 else _project(vertices, s_v, gk[:2])
        via = [v for v, s in zip(vertices, s_v, strict=True) if sj < s < sk]
        # the seed's corners, with the same drift-aware blocks as the seed-based plan
        cand = list(from_polyline((a.x_mm, a.y_mm, a.theta_deg),
                                  np.array([[a.x_mm, a.y_mm], *via, gk[:2]]), maps, cfg,
                                  a.t_s)[1:])
        cur = cand[-1] if cand else a
        if final is not None:
            cand += tip_block(cur.x_mm, cur.y_mm, cur.theta_deg,
                              (final - cur.theta_deg + 180.0) % 360.0 - 180.0, cur.t_s, maps, cfg)
        return cand if clear(a, cand) else None

    return build


def _seed_vertices(seed: SeedPath, res_mm: float) -> np.ndarray:
    v = seed.vertices()
    if len(v) > 2 and math.hypot(*(v[1] - v[0])) < res_mm:  # the hop to the first cell centre
        v = np.concatenate([v[:1], v[2:]])
    return v


def plan_route(grid: OccupancyGrid, robot: Robot, maps: GaitMaps,
               start: tuple[float, float, float], goal: tuple[float, float], created: str,
               config: PlannerConfig = PlannerConfig(),
               clock: Callable[[], float] | None = None) -> PlanResult:
    """Plan from ``start`` (x mm, y mm, θ deg) to ``goal`` (x mm, y mm).

    Plans first keeping ``config.tracking_margin_mm`` of extra clearance; if that finds no
    plan, plans again with none, then with half of it (:func:`_margins`), and only the last
    attempt's error is raised.

    Raises:
        StartInCollision, GoalInCollision, GoalUnreachable: see :mod:`planner.seed`.
        PlanningError: the MPC failed, or no plan passed the collision check.
        ControlToActionMapError: a map whose ω cannot be inverted.
    """
    tick = clock or (lambda: 0.0)
    t0 = tick()
    if math.hypot(start[0] - goal[0], start[1] - goal[1]) <= config.goal_tolerance_mm:
        # already there: the plan is the start pose (after the same start-pose check)
        checker = BodyChecker(grid, Footprint.from_robot(robot))
        if not checker.body_free(*start):
            plan_seed(checker, start, goal)  # raises StartInCollision with its message
        only = (Waypoint(0.0, float(start[0]), float(start[1]), float(start[2]),
                         Gait.RECTILINEAR, 0.0),)
        empty = UnicycleTrajectory(np.zeros(1), np.array([start], float), np.zeros((0, 2)))
        return PlanResult(Plan(robot.name, created, grid.name, only),
                          SeedPath(np.array([start], float)), empty, only, (), "at goal", (),
                          {"seed_s": 0.0, "mpc_s": 0.0, "refine_s": 0.0,
                           "total_s": tick() - t0})
    margins = _margins(config.tracking_margin_mm)
    for margin in margins[:-1]:
        try:
            return _plan_once(grid, robot, maps, start, goal, created, config, tick, t0,
                              margin)
        except PlanningError:
            pass
    return _plan_once(grid, robot, maps, start, goal, created, config, tick, t0, margins[-1])


def _margins(tracking_margin_mm: float) -> tuple[float, ...]:
    """The extra clearances plans are tried with, in turn: the whole tracking margin, none,
    half of it. The margin also shapes the seed path (its clearance), so a route that
    neither finds may be found with half (rooms on maps whose turn drifts as it levels off);
    tried last, it leaves every plan found before as it was."""
    m = tracking_margin_mm
    return (m, 0.0, 0.5 * m) if m > 0 else (0.0,)


def _plan_once(grid: OccupancyGrid, robot: Robot, maps: GaitMaps,
               start: tuple[float, float, float], goal: tuple[float, float], created: str,
               config: PlannerConfig, tick: Callable[[], float], t0: float,
               margin_mm: float) -> PlanResult:
    times: dict[str, float] = {}
    ta = tick()
    if margin_mm < config.tracking_margin_mm:
        times["retry_s"] = ta - t0  # the attempts before that found nothing
    checker = BodyChecker(grid, Footprint.from_robot(robot), extra_clearance_mm=margin_mm)
    config = replace(config, refine=replace(
        config.refine, turning=config.turn_choice(maps, checker.clearance_mm)))
    v_rl = _rectilinear_speed(maps, config)
    w_lo, w_hi = _turn_map(maps, config).omega_range()
    seed = plan_seed(checker, start, goal,
                     SeedCosts(v_rl, min(abs(w_lo), abs(w_hi)), config.turn_penalty_s),
                     goal_radius_mm=0.5 * config.goal_tolerance_mm)
    t1 = tick()
    times["seed_s"] = t1 - ta
    vertices = shortcut(_seed_vertices(seed, grid.resolution_mm), start[2], checker)
    traj = _unicycle(grid, robot, maps, config, checker, start, vertices, v_rl)
    t2 = tick()
    times["mpc_s"] = t2 - t1
    refined = refine(traj, maps, config.refine)  # the paper's pass 3, as it stands
    found = collisions(refined.waypoints, checker)
    problems = [m for _, m in found]
    refined, repaired, found = _repair(traj, vertices, maps, config, checker, refined, found)
    method, wps, remaining = _choose(refined, repaired, found, start, goal, vertices, maps,
                                     config, checker)
    problems += remaining
    t3 = tick()
    times["refine_s"] = t3 - t2
    times["total_s"] = t3 - t0
    plan = Plan(robot.name, created, grid.name, tuple(wps))
    return PlanResult(plan, seed, traj, refined.waypoints, refined.sharp_runs, method,
                      tuple(problems), times, margin_mm)


def _turn_map(maps: GaitMaps, config: PlannerConfig) -> ControlToActionMap:
    """The map of the fastest turning gait of the robot's (Turn-in-Place's by default): the
    seed's turn cost and the MPC's turn-rate bounds."""
    gaits = config.refine.turning.gaits
    return maps.for_gait(max(gaits, key=lambda g: turn_rate_max(maps, g)))


def _rectilinear_speed(maps: GaitMaps, config: PlannerConfig) -> float:
    """Φ^RL_x(0), the crawl speed the passes plan with, once the maps of the robot's gaits
    are known usable.

    Raises:
        ControlToActionMapError: a map whose ω cannot be inverted.
        PlanningError: the Rectilinear map does not crawl forward at κ = 0.
    """
    for g in config.refine.turning.gaits:
        maps.for_gait(g).check_omega_monotone()
    maps.rectilinear.check_omega_monotone()
    v_rl = float(maps.rectilinear.evaluate(0.0)[0])
    if not v_rl > 0:
        raise PlanningError(f"Rectilinear map: x speed at kappa = 0 is {v_rl:g} mm/s; the "
                            "planner needs a forward speed > 0")
    return v_rl


def _unicycle(grid: OccupancyGrid, robot: Robot, maps: GaitMaps, config: PlannerConfig,
              checker: BodyChecker, start: tuple[float, float, float], vertices: np.ndarray,
              v_rl: float) -> UnicycleTrajectory:
    """Pass 2: the unicycle MPC along the seed polyline, its speed within ε of Φ^RL_x(0), its
    turn rate within Turn-in-Place's, kept off the obstacles near the reference by a soft
    term."""
    eps = config.speed_slack_fraction * v_rl
    ref = seed_reference(vertices, start, v_rl * config.interval_s(maps),
                         (v_rl - eps) * config.interval_s(maps))
    w_lo, w_hi = _turn_map(maps, config).omega_range()
    w_soft = config.refine.rl_fraction * maps.rectilinear.omega_range()[1]
    mpc = UnicycleMPC(config.interval_s(maps), v_rl - eps, v_rl + eps, w_lo, w_hi,
                      config.mpc_weights, omega_soft_deg_s=0.95 * w_soft)
    field = ObstaclePoints.near_reference(
        grid.blocked, grid.resolution_mm, grid.origin_mm, ref,
        checker.clearance_needed_mm + config.mpc_clearance_mm, 0.5 * robot.body_length_mm)
    return mpc.compute_trajectory(start, ref, clearance=field)


def _repair(traj: UnicycleTrajectory, vertices: np.ndarray, maps: GaitMaps,
            config: PlannerConfig, checker: BodyChecker, refined: Refined,
            found: list[tuple[int, str]]) -> tuple[Refined, bool, list[tuple[int, str]]]:
    """Pass 3 again, up to ``config.max_repairs`` times, with the unicycle points whose
    waypoints collide handled by checked blocks. Returns the last refined plan, whether any
    point was forced into a block, and that plan's collisions."""
    build = _block_builder(traj, vertices, maps, config.refine, checker)
    forced: set[int] = set()
    for _ in range(config.max_repairs):
        if not found:
            break
        new = forced | _points_to_block(found, refined.anchors)
        if new == forced and forced:
            break
        forced = new
        try:
            refined = refine(traj, maps, config.refine, frozenset(forced), build)
        except PlanningError as exc:  # no checked block joins some run: the seed plan decides
            found = [(0, str(exc))]
            break
        found = collisions(refined.waypoints, checker)
    return refined, bool(forced), found


def _points_to_block(found: list[tuple[int, str]], anchors: tuple[int | None, ...]
                     ) -> set[int]:
    """The unicycle points to force into Turn-in-Place blocks for these colliding waypoints:
    the point a waypoint sits on, or, inside a block, the points on either side of its run
    (which widens it)."""
    points: set[int] = set()
    for i, _ in found:
        here = anchors[i]
        if here is not None:
            points.add(here)
            continue
        before = next((anchors[m] for m in range(i - 1, -1, -1) if anchors[m] is not None),
                      None)
        after = next((anchors[m] for m in range(i + 1, len(anchors))
                      if anchors[m] is not None), None)
        if before is not None and before > 0:
            points.add(before)
        if after is not None:
            points.add(after + 1)
    return points


def _choose(refined: Refined, repaired: bool, found: list[tuple[int, str]],
            start: tuple[float, float, float], goal: tuple[float, float],
            vertices: np.ndarray, maps: GaitMaps, config: PlannerConfig, checker: BodyChecker
            ) -> tuple[str, tuple[Waypoint, ...], list[str]]:
    """The refined plan, or the plan built from the seed polyline when that one is clear and
    faster, or the only one that is clear. Returns (method, waypoints, what is wrong with the
    refined plan).

    Raises:
        PlanningError: neither plan is clear and ends at the goal.
    """
    end = refined.waypoints[-1]
    miss = math.hypot(end.x_mm - goal[0], end.y_mm - goal[1])
    remaining = [m for _, m in found]
    if miss > config.goal_tolerance_mm:
        remaining.append(f"last waypoint is {miss:.0f} mm from the goal (tolerance "
                         f"{config.goal_tolerance_mm:g} mm)")
    method, wps = ("refined+repair" if repaired else "refined"), refined.waypoints
    direct = from_polyline(start, vertices, maps, config.refine)
    direct_problems = check_waypoints(direct, checker)
    if direct_problems and not config.refine.least_drift:
        # the same blocks turning at the rate of least drift, where the fastest drift into
        # an obstacle
        slow = from_polyline(start, vertices, maps, replace(config.refine, least_drift=True))
        if not check_waypoints(slow, checker):
            direct, direct_problems = slow, []
    miss_direct = math.hypot(direct[-1].x_mm - goal[0], direct[-1].y_mm - goal[1])
    if miss_direct > config.goal_tolerance_mm:
        direct_problems.append(f"seed-based plan ends {miss_direct:.0f} mm from the goal")
    if not direct_problems and (remaining or direct[-1].t_s < wps[-1].t_s):
        method, wps = "seed", direct  # checked, and faster (or the only one that is clear)
    elif remaining:
        raise PlanningError("no collision-free plan: the refined plan failed (" + remaining[0]
                            + ") and so did the seed-based one (" + direct_problems[0] + ")")
    return method, wps, remaining
