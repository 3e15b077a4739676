"""Planner benchmark: per scenario, the planning time of each pass, the plan's duration, and its
ratio to a lower bound on the duration of any motion the gaits can make. Prints one JSON object.

The lower bound is the larger of two times, each a bound on its own:

- distance: the pose is the body's centre, a point of the body, so it never enters an
  obstacle, and it moves no faster than the fastest body velocity in the maps,
  max |(ξ_x, ξ_y)| over both gaits and their whole parameter ranges (Turn-in-Place drifts
  too). Any motion from start to goal therefore takes at least the shortest path of a point
  among the blocked cells, divided by that speed.
- heading: the heading turns no faster than max |ξ_ω| over both gaits (with the articulated
  maps that is Rectilinear's, not Turn-in-Place's), and it must turn at least
  :func:`least_turn_deg`.

Turn time and crawl time are not added: the robot turns while it crawls (Rectilinear with
κ ≠ 0), so a sum is no bound — a plan beats it. The plan's own timing follows the maps,
except that a straight crawl is rounded to whole Rectilinear cycles, which can time a short
crawl a little faster than the gait (``plan_fastest_mm_s`` shows by how much).

    python bench/planner.py [--repeats N] [--maps FILE]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
from itertools import pairwise
from pathlib import Path

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from planner.pipeline import plan_route
from planner.world import OccupancyGrid
from snakectl.config import load_robot
from snakectl.mapfiles import load_gait_maps, load_scenario, scenario_names


def map_extremes(maps) -> tuple[float, float, float]:
    """(fastest speed mm/s, fastest turn deg/s, widest angle in deg between the velocity and
    the heading) over both gaits, the fits sampled at 0.5 % of each parameter range."""
    speed = turn = slip = 0.0
    for m in (maps.tip, maps.rectilinear):
        x, y, w = (np.asarray(c, float) for c in
                   m.evaluate(np.linspace(m.param_min, m.param_max, 201)))
        speed = max(speed, float(np.hypot(x, y).max()))
        turn = max(turn, float(np.abs(w).max()), *map(abs, m.omega_range()))
        moving = np.hypot(x, y) > 1e-9
        slip = max(slip, float(np.degrees(np.abs(np.arctan2(y, x)[moving])).max(initial=0.0)))
    return speed, turn, slip


def _clear(grid: OccupancyGrid, pts: np.ndarray) -> np.ndarray:
    """Per point (n, 2) mm: not inside an obstacle. A point on a cell's edge or corner counts
    as clear if any cell it touches is free, so a segment along a wall or through a corner
    where two free cells meet is clear. Off the map is blocked."""
    h, w = grid.blocked.shape
    free = np.zeros(len(pts), bool)
    for dx in (-1e-6, 1e-6):
        for dy in (-1e-6, 1e-6):
            ix = np.floor((pts[:, 0] + dx - grid.origin_mm[0]) / grid.resolution_mm).astype(int)
            iy = np.floor((pts[:, 1] + dy - grid.origin_mm[1]) / grid.resolution_mm).astype(int)
            inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
            free[inside] |= ~grid.blocked[iy[inside], ix[inside]]
    return free


def shortest_point_path_mm(grid: OccupancyGrid, start: tuple[float, float],
                           goal: tuple[float, float]) -> float:
    """Length of the shortest path of a point from start to goal among the blocked cells.

    A shortest path among polygons bends only at their convex corners, so it is the shortest
    path in the graph of start, goal and the cells' convex corners (one blocked cell of the
    four around a grid point, or two diagonal ones), joined wherever the segment is clear.
    Segments are tested at points a quarter cell apart: a test that misses a sliver of an
    obstacle joins too much, which can only make the length shorter — still a bound.
    """
    # the four cells around each grid point, off the map blocked: window (iy, ix) of the
    # padded grid surrounds the point origin + (ix, iy)·res
    b = np.pad(grid.blocked, 1, constant_values=True)
    a, c, d, e = b[:-1, :-1], b[:-1, 1:], b[1:, :-1], b[1:, 1:]
    n_blocked = a.astype(int) + c + d + e
    convex = (n_blocked == 1) | ((n_blocked == 2) & (a == e))
    iy, ix = np.nonzero(convex)
    corners = np.stack([ix, iy], 1) * grid.resolution_mm + np.asarray(grid.origin_mm)
    nodes = np.vstack([start, goal, corners])
    n = len(nodes)
    step = 0.25 * grid.resolution_mm
    rows, cols, lengths = [], [], []
    for i in range(n - 1):
        for j in range(i + 1, n):
            length = float(np.hypot(*(nodes[j] - nodes[i])))
            u = np.linspace(0.0, 1.0, max(2, math.ceil(length / step) + 1))[:, None]
            if _clear(grid, nodes[i] + u * (nodes[j] - nodes[i])).all():
                rows.append(i)
                cols.append(j)
                lengths.append(length)
    graph = csr_matrix((lengths, (rows, cols)), shape=(n, n))
    return float(dijkstra(graph, directed=False, indices=0)[1])


def least_turn_deg(start: tuple[float, float, float], goal: tuple[float, float],
                   slip_deg: float) -> float:
    """The least total heading change of any motion from ``start`` to ``goal`` whose velocity
    stays within ``slip_deg`` of the heading.

    If the heading stays within [θ0 − a, θ0 + b], every velocity, and so the displacement,
    points within [θ0 − a − slip, θ0 + b + slip]; while that is narrower than 180° it must
    hold the bearing φ of the goal from θ0, so the turn a + b ≥ |φ| − slip; otherwise
    a + b ≥ 180° − 2·slip.
    """
    bearing = math.degrees(math.atan2(goal[1] - start[1], goal[0] - start[0]))
    phi = abs((bearing - start[2] + 180.0) % 360.0 - 180.0)
    return max(0.0, min(phi - slip_deg, 180.0 - 2.0 * slip_deg))


def lower_bound(grid: OccupancyGrid, maps, start, goal) -> dict:
    speed, turn, slip = map_extremes(maps)
    length = shortest_point_path_mm(grid, start[:2], goal)
    heading = least_turn_deg(start, goal, slip)
    return {"shortest_path_mm": round(length, 1), "least_turn_deg": round(heading, 1),
            "fastest_speed_mm_s": round(speed, 3), "fastest_turn_deg_s": round(turn, 3),
            "lower_bound_s": round(max(length / speed, heading / turn), 2)}


def fastest_step_mm_s(plan) -> float:
    """The plan's fastest step between waypoints (straight-line distance ÷ time)."""
    w = plan.waypoints
    return max((math.hypot(b.x_mm - a.x_mm, b.y_mm - a.y_mm) / (b.t_s - a.t_s)
                for a, b in pairwise(w) if b.t_s > a.t_s), default=0.0)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--maps", default=None)
    args = ap.parse_args()
    robot = load_robot()
    maps = load_gait_maps(args.maps)
    out = {"maps_model": maps.tip.model, "repeats": args.repeats, "scenarios": {}}
    for name in scenario_names():
        sc, grid = load_scenario(name)
        runs = [plan_route(grid, robot, maps, sc.start, sc.goal, "2026-01-01T00:00:00+00:00",
                           clock=time.perf_counter) for _ in range(args.repeats)]
        r = runs[-1]
        keys = sorted({k for x in runs for k in x.pass_times_s})
        times = {k: round(statistics.median(x.pass_times_s.get(k, 0.0) for x in runs), 3)
                 for k in keys}
        lb = lower_bound(grid, maps, sc.start, sc.goal)
        out["scenarios"][name] = {
            "planning_time_s": times,
            "plan_duration_s": round(r.plan.duration_s, 2),
            "plan_length_mm": round(r.plan.length_mm, 1),
            "plan_fastest_mm_s": round(fastest_step_mm_s(r.plan), 3),
            "gait_switches": r.plan.gait_switches,
            "method": r.method,
            "tracking_margin_mm": r.tracking_margin_mm,
            **lb,
            "duration_ratio": round(r.plan.duration_s / lb["lower_bound_s"], 3),
            "goal_under_2_s": times["total_s"] < 2.0,
            "ratio_under_1_3": r.plan.duration_s / lb["lower_bound_s"] <= 1.3,
        }
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
