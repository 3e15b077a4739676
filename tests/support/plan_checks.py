"""An independent collision checker for the tests: the body as the exact L × W rectangle,
the occupied cells as squares, and the separating-axis theorem — no distance transform, none of
the planner's code."""

from __future__ import annotations

import math

import numpy as np
import shapely


class RectangleChecker:
    def __init__(self, blocked: np.ndarray, resolution_mm: float, origin_mm: tuple[float, float],
                 length_mm: float = 800.0, width_mm: float = 60.0) -> None:
        iy, ix = np.nonzero(blocked)
        self.cx = origin_mm[0] + (ix + 0.5) * resolution_mm
        self.cy = origin_mm[1] + (iy + 0.5) * resolution_mm
        self.h = resolution_mm / 2
        h, w = blocked.shape
        self.bounds = (origin_mm[0], origin_mm[0] + w * resolution_mm,
                       origin_mm[1], origin_mm[1] + h * resolution_mm)
        self.hl, self.hw = length_mm / 2, width_mm / 2

    def collides(self, x: float, y: float, theta_deg: float) -> bool:
        t = math.radians(theta_deg)
        c, s = math.cos(t), math.sin(t)
        # off the map: any corner outside
        for a, b in ((1, 1), (1, -1), (-1, 1), (-1, -1)):
            px = x + a * self.hl * c - b * self.hw * s
            py = y + a * self.hl * s + b * self.hw * c
            x0, x1, y0, y1 = self.bounds
            if not (x0 <= px <= x1 and y0 <= py <= y1):
                return True
        dx, dy = self.cx - x, self.cy - y
        ex = self.hl * abs(c) + self.hw * abs(s)
        ey = self.hl * abs(s) + self.hw * abs(c)
        near = (np.abs(dx) < ex + self.h) & (np.abs(dy) < ey + self.h)
        if not near.any():
            return False
        dx, dy = dx[near], dy[near]
        u = dx * c + dy * s
        n = -dx * s + dy * c
        r = self.h * (abs(c) + abs(s))
        hit = (np.abs(u) < self.hl + r) & (np.abs(n) < self.hw + r)
        return bool(hit.any())

    def arc_collides(self, x: float, y: float, theta_deg: float, kappa: float) -> bool:
        """The body bent along an arc of curvature κ (1/mm) through the pose: its axis must
        keep W/2 from every blocked square."""
        s = np.linspace(-self.hl, self.hl, 81)
        bx = np.sin(kappa * s) / kappa if kappa else s
        by = (1 - np.cos(kappa * s)) / kappa if kappa else 0 * s
        t = math.radians(theta_deg)
        px = x + bx * math.cos(t) - by * math.sin(t)
        py = y + bx * math.sin(t) + by * math.cos(t)
        near = (np.abs(self.cx - x) < self.hl + 100) & (np.abs(self.cy - y) < self.hl + 100)
        cx, cy = self.cx[near], self.cy[near]
        if cx.size == 0:
            return False
        dx = np.maximum(np.abs(px[:, None] - cx[None]) - self.h, 0)
        dy = np.maximum(np.abs(py[:, None] - cy[None]) - self.h, 0)
        return bool((np.sqrt(dx**2 + dy**2) < self.hw).any())

    def plan_collisions(self, waypoints, turn_step_deg: float = 1.0,
                        move_step_mm: float = 10.0) -> list[str]:
        """Waypoints, and the in-place turns and crawls between them, sampled finely."""
        bad = []
        for i, w in enumerate(waypoints):
            if self.collides(w.x_mm, w.y_mm, w.theta_deg):
                bad.append(f"waypoint {i} at ({w.x_mm:.0f}, {w.y_mm:.0f}, {w.theta_deg:.1f})")
            if w.gait == "rectilinear" and w.param and i > 0 and self.arc_collides(
                    w.x_mm, w.y_mm, w.theta_deg, w.param):
                bad.append(f"waypoint {i}: the body bent along kappa = {w.param:.2e} 1/mm")
            if i == 0:
                continue
            a = waypoints[i - 1]
            d = math.hypot(w.x_mm - a.x_mm, w.y_mm - a.y_mm)
            dth = w.theta_deg - a.theta_deg
            n = max(2, math.ceil(max(d / move_step_mm, abs(dth) / turn_step_deg)) + 1)
            for u in np.linspace(0, 1, n)[1:-1]:
                if self.collides(a.x_mm + u * (w.x_mm - a.x_mm), a.y_mm + u * (w.y_mm - a.y_mm),
                                 a.theta_deg + u * dth):
                    bad.append(f"between waypoints {i - 1} and {i} (u = {u:.2f})")
                    break
        return bad


def chain_collisions(robot, grid, samples) -> list[str]:
    """Every (time, link) at which a link of the chain touches an obstacle of ``grid``:
    ``samples`` are (t_s, the 14 chain points in the world, mm); each link is checked as a
    link-length × body-width rectangle between its two points."""
    chk = RectangleChecker(grid.blocked, grid.resolution_mm, grid.origin_mm,
                           length_mm=robot.link_length_mm, width_mm=robot.body_width_mm)
    bad = []
    for t_s, links in samples:
        p = np.asarray(links, dtype=float)
        for i in range(len(p) - 1):
            mid = 0.5 * (p[i] + p[i + 1])
            d = p[i + 1] - p[i]
            if chk.collides(mid[0], mid[1], math.degrees(math.atan2(d[1], d[0]))):
                bad.append(f"t = {t_s:.2f} s, link {i + 1}")
    return bad


def steps_beyond_maps(waypoints, maps, rel_tol: float = 1e-6) -> list[str]:
    """Every step of a plan that asks more than the maps give at the step's own gait and
    parameter: its chord over its time faster than |(Φ_x, Φ_y)(param)|, or its heading
    change over its time faster than |Φ_ω(param)| (the chord of an arc is never longer
    than the arc, so a step within these is one the gait can make)."""
    out = []
    for i in range(1, len(waypoints)):
        a, b = waypoints[i - 1], waypoints[i]
        dt = b.t_s - a.t_s
        m = maps.tip if b.gait == "tip" else maps.rectilinear
        x, y, w = (float(c) for c in m.evaluate(b.param))
        v = math.hypot(b.x_mm - a.x_mm, b.y_mm - a.y_mm) / dt
        turn = abs(b.theta_deg - a.theta_deg) / dt
        if v > math.hypot(x, y) * (1 + rel_tol) + 1e-9:
            out.append(f"waypoints[{i}] ({b.gait}, {b.param:.4g}) at t {a.t_s:.1f}-{b.t_s:.1f} s: "
                       f"{v:.2f} mm/s, the maps give {math.hypot(x, y):.2f}")
        if turn > abs(w) * (1 + rel_tol) + 1e-9:
            out.append(f"waypoints[{i}] ({b.gait}, {b.param:.4g}) at t {a.t_s:.1f}-{b.t_s:.1f} s: "
                       f"{turn:.3f} deg/s, the maps give {abs(w):.3f}")
    return out


# ---------------------------------------------------------------- two robots' bodies
def links(robot, poses: np.ndarray) -> np.ndarray:
    """(n, links) shapely polygons: each pose's straight body, link by link."""
    ell, hw = robot.link_length_mm, robot.body_width_mm / 2
    a = -robot.body_length_mm / 2 + ell * np.arange(robot.link_count)
    u = np.stack([a, a + ell, a + ell, a, a], axis=1)  # (links, 5) along the body
    v = np.array([-hw, -hw, hw, hw, -hw])
    th = np.radians(poses[:, 2])[:, None, None]
    x = poses[:, 0, None, None] + np.cos(th) * u - np.sin(th) * v
    y = poses[:, 1, None, None] + np.sin(th) * u + np.cos(th) * v
    return shapely.polygons(np.stack([x, y], axis=-1))


def poses_at(plan, start_s: float, t: np.ndarray) -> np.ndarray:
    """(n, 3): the plan's waypoints interpolated at ``t`` (idle before and after)."""
    w = plan.waypoints
    ts = np.array([p.t_s for p in w]) - w[0].t_s + start_s
    return np.stack([np.interp(t, ts, [getattr(p, k) for p in w])
                     for k in ("x_mm", "y_mm", "theta_deg")], axis=1)


def closest_mm(robot, a: tuple, b: tuple, step_s: float = 0.05
               ) -> float:
    """The least distance between the two bodies' links over time (inf when they never
    come within 2 m); the rectangles are built only where the centres are near."""
    t_end = max(p.duration_s + s for p, s in (a, b)) + 5.0
    ts = np.arange(min(a[1], b[1]), t_end, step_s)
    pa, pb = poses_at(*a, ts), poses_at(*b, ts)
    near = np.hypot(*(pa[:, :2] - pb[:, :2]).T) < robot.body_length_mm + 1200.0
    if not near.any():
        return math.inf
    la, lb = links(robot, pa[near]), links(robot, pb[near])
    return float(shapely.distance(la[:, :, None], lb[:, None, :]).min())
