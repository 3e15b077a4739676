"""The body's footprint and the planner's collision test.

The straight body is an 800 mm segment of the robot's width along the heading (a rectangle
L × W). Turning in place about its centre it sweeps two opposite circular sectors of radius
L/2 (inflated by W/2) — inside the disk of radius L/2 + W/2; the planner tests the exact
swept sectors of each partial turn, which is what lets it turn at the corner of an 800 mm
corridor where the whole disk would not fit.

Test used: the Euclidean distance transform of the free cells (distance from a cell centre to
the nearest blocked cell centre). For a query point p in cell c, the distance from p to any
blocked *square* is at least ``dt(c) − res·√2``; the body's axis (or swept sector) is sampled
with spacing ``step`` so every point of it is within ``step·√2/2`` of a sample. A sample is
clear when ``dt(c) > W/2 + res·√2 + step·√2/2 (+ an optional extra clearance)`` —
conservative, never optimistic. Off the map counts as blocked.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from gaits.robot import Robot
from planner.world import OccupancyGrid


@dataclass(frozen=True)
class Footprint:
    """Body length and width, mm."""

    length_mm: float = 800.0
    width_mm: float = 60.0

    @classmethod
    def from_robot(cls, robot: Robot) -> Footprint:
        return cls(robot.body_length_mm, robot.body_width_mm)

    @property
    def turn_radius_mm(self) -> float:
        """Radius of the disk a full turn in place sweeps: L/2 + W/2."""
        return 0.5 * (self.length_mm + self.width_mm)


class BodyChecker:
    """Collision test of body poses, straight moves and in-place turns on one grid.

    Poses are (x mm, y mm, θ deg). Built once per map (one distance transform).
    """

    def __init__(self, grid: OccupancyGrid, footprint: Footprint, step_mm: float | None = None,
                 extra_clearance_mm: float = 0.0):
        self.grid = grid
        self.footprint = footprint
        res = grid.resolution_mm
        self.step_mm = float(step_mm or res / 2.0)
        padded = np.pad(grid.blocked, 1, constant_values=True)  # off the map is blocked
        dt = distance_transform_edt(~padded)[1:-1, 1:-1] * res
        self.extra_clearance_mm = float(extra_clearance_mm)
        self.clearance_needed_mm = (0.5 * footprint.width_mm + res * math.sqrt(2.0)
                                    + self.step_mm * math.sqrt(2.0) / 2.0 + extra_clearance_mm)
        #: cells whose centre is far enough from every blocked cell for a body sample
        self.ok = dt > self.clearance_needed_mm
        self.distance_mm = dt

    # ------------------------------------------------------------------ points
    def points_clear(self, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
        """Per point: True if a body sample there is clear."""
        g = self.grid
        x0, y0 = g.origin_mm
        ix = np.floor((np.asarray(xs) - x0) / g.resolution_mm).astype(np.int64)
        iy = np.floor((np.asarray(ys) - y0) / g.resolution_mm).astype(np.int64)
        h, w = self.ok.shape
        inside = (ix >= 0) & (ix < w) & (iy >= 0) & (iy < h)
        out = np.zeros(ix.shape, dtype=bool)
        out[inside] = self.ok[iy[inside], ix[inside]]
        return out

    def axis_offsets(self, theta_deg: float, extra_mm: float = 0.0) -> np.ndarray:
        """Sample offsets (n, 2) along the body axis, spacing ≤ step."""
        half = 0.5 * self.footprint.length_mm + extra_mm
        n = max(2, math.ceil(2 * half / self.step_mm) + 1)
        s = np.linspace(-half, half, n)
        t = math.radians(theta_deg)
        return np.stack([s * math.cos(t), s * math.sin(t)], axis=1)

    def sweep_offsets(self, theta0_deg: float, theta1_deg: float) -> np.ndarray:
        """Sample offsets of the two sectors the body sweeps turning θ0 → θ1 (shorter way)."""
        d = (theta1_deg - theta0_deg + 180.0) % 360.0 - 180.0
        half = 0.5 * self.footprint.length_mm
        radii = np.linspace(0.0, half, max(2, math.ceil(half / self.step_mm) + 1))
        pts = []
        a0 = math.radians(theta0_deg)
        for r in radii:
            n = max(2, math.ceil(abs(math.radians(d)) * r / self.step_mm) + 1)
            a = a0 + np.linspace(0.0, math.radians(d), n)
            c, s = r * np.cos(a), r * np.sin(a)
            pts.append(np.stack([c, s], 1))
            pts.append(np.stack([-c, -s], 1))
        return np.concatenate(pts)

    def clearance_mm(self, x: float, y: float) -> float:
        """The radius of the free circle about (x, y), mm: no blocked cell inside it
        (``dt(c) − res·√2``, conservative as the test; 0 off the map or on a blocked cell)."""
        g = self.grid
        ix = math.floor((x - g.origin_mm[0]) / g.resolution_mm)
        iy = math.floor((y - g.origin_mm[1]) / g.resolution_mm)
        h, w = self.distance_mm.shape
        if not (0 <= ix < w and 0 <= iy < h):
            return 0.0
        return max(0.0, float(self.distance_mm[iy, ix]) - g.resolution_mm * math.sqrt(2.0))

    # ------------------------------------------------------------------ tests
    def body_free(self, x: float, y: float, theta_deg: float) -> bool:
        o = self.axis_offsets(theta_deg)
        return bool(np.all(self.points_clear(x + o[:, 0], y + o[:, 1])))

    def poses_free(self, poses: np.ndarray, kappa_per_mm: float = 0.0) -> bool:
        """All poses (n, 3) [mm, mm, deg] clear — one vectorised test.

        With ``kappa_per_mm`` the body is the arc of that curvature through the pose, tangent
        to the heading (the Rectilinear gait's reference arc,
        docs/design.md#6-the-shape-of-the-rectilinear-gait) instead of the straight segment.
        """
        p = np.asarray(poses, dtype=float).reshape(-1, 3)
        half = 0.5 * self.footprint.length_mm
        s = np.linspace(-half, half, max(2, math.ceil(2 * half / self.step_mm) + 1))
        if abs(kappa_per_mm) < 1e-12:
            bx, by = s, np.zeros_like(s)
        else:
            bx = np.sin(kappa_per_mm * s) / kappa_per_mm
            by = (1.0 - np.cos(kappa_per_mm * s)) / kappa_per_mm
        t = np.radians(p[:, 2])[:, None]
        c, si = np.cos(t), np.sin(t)
        xs = p[:, :1] + bx[None, :] * c - by[None, :] * si
        ys = p[:, 1:2] + bx[None, :] * si + by[None, :] * c
        return bool(np.all(self.points_clear(xs, ys)))

    def turn_free(self, x: float, y: float, theta0_deg: float, theta1_deg: float) -> bool:
        """The in-place turn θ0 → θ1 (the shorter way) sweeps only free space."""
        o = self.sweep_offsets(theta0_deg, theta1_deg)
        return bool(np.all(self.points_clear(x + o[:, 0], y + o[:, 1])))

    def move_free(self, p0: tuple[float, float, float], p1: tuple[float, float, float]) -> bool:
        """A crawl from pose p0 to p1, heading and position interpolated (a short RL step)."""
        dist = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
        dth = (p1[2] - p0[2] + 180.0) % 360.0 - 180.0
        # the body's farthest point moves by at most dist + (L/2)·|Δθ|
        travel = dist + 0.5 * self.footprint.length_mm * math.radians(abs(dth))
        n = max(2, math.ceil(travel / self.step_mm) + 1)
        for u in np.linspace(0.0, 1.0, n):
            if not self.body_free(p0[0] + u * (p1[0] - p0[0]), p0[1] + u * (p1[1] - p0[1]),
                                  p0[2] + u * dth):
                return False
        return True

    def segment_free(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        """Crawling straight from (x0, y0) to (x1, y1) heading along the line."""
        length = math.hypot(x1 - x0, y1 - y0)
        if length < 1e-9:
            return True
        th = math.degrees(math.atan2(y1 - y0, x1 - x0))
        o = self.axis_offsets(th, extra_mm=0.5 * length)
        cx, cy = 0.5 * (x0 + x1), 0.5 * (y0 + y1)
        return bool(np.all(self.points_clear(cx + o[:, 0], cy + o[:, 1])))
