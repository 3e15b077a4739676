"""Pass 1: a collision-free seed path for the body — Dijkstra on a heading lattice.

Why this algorithm: the body is an 800 mm segment, so whether it fits depends on its heading;
a disk footprint (radius 430 mm) would not pass an 800 mm corridor at all. The lattice state is
(cell, heading), 8 headings 45° apart; the moves are the two things the robot's gaits can do —
crawl one cell forward along the heading (Rectilinear) and turn in place by 45°
(Turn-in-Place) — and an edge exists only where :class:`~planner.footprint.BodyChecker` says
the body (or the swept sectors of the turn) is clear. Every edge test is precomputed for the
whole grid with array shifts, and the search is scipy's compiled Dijkstra, so a 12 m × 8 m map
at 25 mm is searched in well under a second. Edge costs are seconds: distance ÷ Rectilinear
speed, turn ÷ Turn-in-Place rate, plus a per-turn penalty.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from planner.errors import GoalInCollision, GoalUnreachable, StartInCollision
from planner.footprint import BodyChecker

HEADINGS = 8
_DIRS = [(1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1)]  # (dx, dy)


@dataclass(frozen=True)
class SeedCosts:
    """Edge costs in seconds: speeds from the maps, and the penalty that discourages turns."""

    speed_mm_s: float = 36.0
    turn_rate_deg_s: float = 4.58
    turn_penalty_s: float = 4.0
    #: crawling where the body's centre is closer than this to an obstacle costs up to
    #: ``clearance_weight`` times more: paths keep off walls where there is room
    preferred_clearance_mm: float = 400.0
    clearance_weight: float = 0.5


@dataclass(frozen=True)
class SeedPath:
    """Poses (n, 3) [x mm, y mm, θ deg] from the start pose to the goal cell; a pose repeats
    its position where the body turns in place."""

    poses: np.ndarray

    @property
    def length_mm(self) -> float:
        d = np.diff(self.poses[:, :2], axis=0)
        return float(np.sum(np.hypot(d[:, 0], d[:, 1])))

    @property
    def total_turn_deg(self) -> float:
        d = np.diff(self.poses[:, 2])
        return float(np.sum(np.abs((d + 180.0) % 360.0 - 180.0)))

    def vertices(self) -> np.ndarray:
        """The polyline's corners (m, 2): start, every place the direction changes (a
        reversal too), end."""
        p = self.poses[:, :2]
        keep = [0]
        for i in range(1, len(p) - 1):
            a, b = p[i] - p[keep[-1]], p[i + 1] - p[i]
            if np.hypot(*b) < 1e-9:
                continue
            cross = abs(a[0] * b[1] - a[1] * b[0])
            # a turn, or a reversal on the same line (a turn round in a dead end)
            if np.hypot(*a) > 1e-9 and (cross > 1e-6 * np.hypot(*a) * np.hypot(*b)
                                        or float(a @ b) < 0.0):
                keep.append(i)
        keep.append(len(p) - 1)
        return p[keep]


def _shift_and(ok_pad: np.ndarray, pad: int, shifts: np.ndarray, shape: tuple[int, int]
               ) -> np.ndarray:
    h, w = shape
    out = np.ones(shape, dtype=bool)
    for dy, dx in shifts:
        out &= ok_pad[pad + dy: pad + dy + h, pad + dx: pad + dx + w]
    return out


def lattice_masks(checker: BodyChecker) -> tuple[np.ndarray, np.ndarray]:
    """(body_ok[h, iy, ix], turn_ok[h, iy, ix]): body at heading h fits at the cell centre;
    the turn h → h+1 is clear there."""
    res = checker.grid.resolution_mm
    shape = checker.ok.shape
    pad = math.ceil(0.5 * checker.footprint.length_mm / res) + 2
    ok_pad = np.pad(checker.ok, pad, constant_values=False)

    def shifts(off: np.ndarray) -> np.ndarray:
        s = np.floor(0.5 + off / res).astype(np.int64)  # cell of centre + offset
        return np.unique(s[:, ::-1], axis=0)  # (dy, dx)

    body = np.stack([_shift_and(ok_pad, pad, shifts(checker.axis_offsets(45.0 * h)), shape)
                     for h in range(HEADINGS)])
    turn = np.stack([
        _shift_and(ok_pad, pad, shifts(checker.sweep_offsets(45.0 * h, 45.0 * (h + 1))), shape)
        & body[h] & body[(h + 1) % HEADINGS] for h in range(HEADINGS)])
    return body, turn


def plan_seed(checker: BodyChecker, start: tuple[float, float, float],
              goal: tuple[float, float], costs: SeedCosts = SeedCosts(),
              goal_radius_mm: float = 0.0) -> SeedPath:
    """Cheapest lattice path from the start pose to a cell within ``goal_radius_mm`` of the
    goal (the goal's own cell at least): the body cannot move sideways, so near a wall the goal
    may be reachable only from a neighbouring line of cells.

    Raises:
        StartInCollision: the body at the start pose is not clear.
        GoalInCollision: the goal point is in an obstacle, or the body fits there at no heading.
        GoalUnreachable: no path joins them.
    """
    _check_start_and_goal_point(checker, start, goal)
    body, turn = lattice_masks(checker)
    cells = _goal_cells(checker, body, goal, goal_radius_mm)
    graph, start_node = _lattice_graph(checker, body, turn, costs, start)
    dist, pred = dijkstra(  # type: ignore[call-overload]  # scipy-stubs take no int indices
        graph, directed=True, indices=start_node, return_predecessors=True)
    h, w = checker.ok.shape
    goal_nodes = np.array([k * h * w + iy * w + ix for k in range(HEADINGS) for iy, ix in cells])
    best = goal_nodes[np.argmin(dist[goal_nodes])]
    if not np.isfinite(dist[best]):
        raise GoalUnreachable(f"goal ({goal[0]:g} mm, {goal[1]:g} mm) cannot be reached from "
                              f"({start[0]:g} mm, {start[1]:g} mm): no collision-free path for "
                              f"the {checker.footprint.length_mm:g} mm body")
    chain = []
    node = int(best)
    while node != start_node:
        chain.append(node)
        node = int(pred[node])
    chain.reverse()
    return _seed_path(checker, start, chain)


def _check_start_and_goal_point(checker: BodyChecker, start: tuple[float, float, float],
                                goal: tuple[float, float]) -> None:
    """Raise StartInCollision or GoalInCollision for what needs no lattice to see."""
    xs, ys, ths = start
    if not checker.body_free(xs, ys, ths):
        raise StartInCollision(f"start pose ({xs:g} mm, {ys:g} mm, {ths:g} deg): the body "
                               f"({checker.footprint.length_mm:g} x "
                               f"{checker.footprint.width_mm:g} mm) overlaps an obstacle or "
                               "leaves the map")
    gx, gy = goal
    if checker.grid.is_blocked_point(gx, gy):
        raise GoalInCollision(f"goal ({gx:g} mm, {gy:g} mm) lies inside an obstacle or off the "
                              "map")


def _goal_cells(checker: BodyChecker, body: np.ndarray, goal: tuple[float, float],
                goal_radius_mm: float) -> list[tuple[int, int]]:
    """The cells (iy, ix) within ``goal_radius_mm`` of the goal (its own cell at least).

    Raises:
        GoalInCollision: the body fits at none of them, at any heading.
    """
    grid = checker.grid
    h, w = checker.ok.shape
    gx, gy = goal
    giy, gix = grid.cell_of(gx, gy)
    r = max(0, math.floor(goal_radius_mm / grid.resolution_mm))
    cells = [(iy, ix) for iy in range(giy - r, giy + r + 1) for ix in range(gix - r, gix + r + 1)
             if 0 <= iy < h and 0 <= ix < w
             and math.hypot(*(np.subtract(grid.centre_of(iy, ix), goal))) <= max(
                 goal_radius_mm, 0.75 * grid.resolution_mm)]
    if not any(body[:, iy, ix].any() for iy, ix in cells):
        raise GoalInCollision(f"goal ({gx:g} mm, {gy:g} mm): the body fits there at no heading "
                              f"(clearance {checker.distance_mm[giy, gix]:.0f} mm, needs "
                              f"{checker.clearance_needed_mm:.0f} mm along its whole length)")
    return cells


def _lattice_graph(checker: BodyChecker, body: np.ndarray, turn: np.ndarray,
                   costs: SeedCosts, start: tuple[float, float, float]
                   ) -> tuple[csr_matrix, int]:
    """The lattice as a directed graph with edge costs in seconds, and its start node.

    Node ``k·h·w + iy·w + ix`` is the body at cell (iy, ix) facing 45°·k; one more node, the
    start, joins the start pose to the lattice headings it can turn to there.
    """
    grid = checker.grid
    h, w = checker.ok.shape
    n = HEADINGS * h * w
    idx = np.arange(h * w).reshape(h, w)
    rows, cols, cost = [], [], []
    res = grid.resolution_mm
    for k, (dx, dy) in enumerate(_DIRS):
        src = body[k].copy()
        # destination cell must exist and fit
        dst_ok = np.zeros_like(src)
        ys0, ys1 = max(0, -dy), h - max(0, dy)
        xs0, xs1 = max(0, -dx), w - max(0, dx)
        dst_ok[ys0:ys1, xs0:xs1] = body[k][ys0 + dy: ys1 + dy, xs0 + dx: xs1 + dx]
        src &= dst_ok
        s = idx[src]
        rows.append(k * h * w + s)
        cols.append(k * h * w + s + dy * w + dx)
        near = np.clip(1.0 - checker.distance_mm[src] / costs.preferred_clearance_mm, 0.0, 1.0)
        cost.append(res * math.hypot(dx, dy) / costs.speed_mm_s
                    * (1.0 + costs.clearance_weight * near))
    turn_cost = 45.0 / costs.turn_rate_deg_s + costs.turn_penalty_s
    for k in range(HEADINGS):
        s = idx[turn[k]]
        k1 = (k + 1) % HEADINGS
        for a, b in ((k, k1), (k1, k)):
            rows.append(a * h * w + s)
            cols.append(b * h * w + s)
            cost.append(np.full(s.size, turn_cost))
    # the start node n: turn from the start heading to each lattice heading, where clear
    xs, ys, ths = start
    siy, six = grid.cell_of(xs, ys)
    for k in range(HEADINGS):
        if body[k, siy, six] and checker.turn_free(xs, ys, ths, 45.0 * k):
            dth = abs((45.0 * k - ths + 180.0) % 360.0 - 180.0)
            rows.append(np.array([n]))
            cols.append(np.array([k * h * w + siy * w + six]))
            cost.append(np.array([dth / costs.turn_rate_deg_s
                                  + (costs.turn_penalty_s if dth > 1.0 else 0.0) + 1e-6]))
    r, c, v = np.concatenate(rows), np.concatenate(cols), np.concatenate(cost)
    return csr_matrix((v, (r, c)), shape=(n + 1, n + 1)), n


def _seed_path(checker: BodyChecker, start: tuple[float, float, float], chain: list[int]
               ) -> SeedPath:
    """The poses of a chain of lattice nodes after the start pose, θ kept continuous."""
    grid = checker.grid
    h, w = checker.ok.shape
    poses = [tuple(start)]
    for node in chain:
        k, rem = divmod(node, h * w)
        iy, ix = divmod(rem, w)
        cx, cy = grid.centre_of(iy, ix)
        th = 45.0 * k
        prev = poses[-1][2]
        th = prev + (th - prev + 180.0) % 360.0 - 180.0  # keep θ continuous
        poses.append((cx, cy, th))
    return SeedPath(np.array(poses, dtype=float))


def shortcut(vertices: np.ndarray, start_theta_deg: float, checker: BodyChecker) -> np.ndarray:
    """Greedy line-of-sight simplification of the seed polyline for the body.

    From each kept corner, jump to the farthest later corner that the body reaches by one turn
    in place (its swept sectors clear) and one straight crawl (clear); the lattice's own
    corners always qualify, so the result is never worse than the input.
    """
    v = np.asarray(vertices, dtype=float)
    out = [v[0]]
    i, heading = 0, start_theta_deg
    while i < len(v) - 1:
        for m in range(len(v) - 1, i, -1):
            d = v[m] - v[i]
            th = math.degrees(math.atan2(d[1], d[0]))
            if m == i + 1 or (checker.segment_free(v[i][0], v[i][1], v[m][0], v[m][1])
                              and checker.turn_free(v[i][0], v[i][1], heading, th)):
                out.append(v[m])
                i, heading = m, th
                break
    return np.array(out)
