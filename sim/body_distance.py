"""How close two robots' bodies come: the distance between their link rectangles.

A body is its chain of 14 points in the ground plane (tail end, 12 joints, head end, as a
trajectory sample holds them, mm); each of its 13 links is the rectangle along the segment
between two neighbouring points, as long as the segment and as wide as the body. The
distance of two bodies is the least distance between a link rectangle of one and a link
rectangle of the other: exact for separated rectangles (the nearest pair of points of two
disjoint convex polygons has a vertex of one of them), and where two overlap, minus their
penetration depth (the least overlap of their projections on the four edge normals, the
separating axis theorem), so a negative distance says how far the bodies would have
passed into each other.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sim.errors import SimulationError


def link_rectangles(chain_xy_mm: np.ndarray, width_mm: float) -> np.ndarray:
    """The corners (links, 4, 2) of each link's rectangle, in order round it (mm)."""
    p = np.asarray(chain_xy_mm, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2:
        raise SimulationError(f"a chain of shape {p.shape}: need (points >= 2, 2) in mm")
    a, b = p[:-1], p[1:]
    d = b - a
    length = np.linalg.norm(d, axis=1, keepdims=True)
    u = np.where(length > 1e-9, d / np.maximum(length, 1e-9), np.array([1.0, 0.0]))
    n = np.stack([-u[:, 1], u[:, 0]], axis=1) * (0.5 * width_mm)
    return np.stack([a - n, b - n, b + n, a + n], axis=1)


def _point_segment(pts: np.ndarray, s0: np.ndarray, s1: np.ndarray) -> np.ndarray:
    """Distances of points (..., 2) to segments (..., 2)–(..., 2), broadcast."""
    d = s1 - s0
    t = np.clip(((pts - s0) * d).sum(-1) / np.maximum((d * d).sum(-1), 1e-12), 0.0, 1.0)
    out: np.ndarray = np.linalg.norm(pts - (s0 + t[..., None] * d), axis=-1)
    return out


def rectangles_distance_mm(ra: np.ndarray, rb: np.ndarray) -> float:
    """The least signed distance between any rectangle of ``ra`` (m, 4, 2) and any of
    ``rb`` (n, 4, 2) (module doc): positive apart, negative overlapping by that much."""
    A, B = ra[:, None], rb[None, :]  # (m, 1, 4, 2), (1, n, 4, 2)
    # the four edge normals of each pair: A's two, B's two
    ea = ra[:, 1] - ra[:, 0], ra[:, 3] - ra[:, 0]
    eb = rb[:, 1] - rb[:, 0], rb[:, 3] - rb[:, 0]
    axes = np.stack(np.broadcast_arrays(ea[0][:, None], ea[1][:, None],
                                        eb[0][None, :], eb[1][None, :]), axis=2)
    axes = axes / np.maximum(np.linalg.norm(axes, axis=-1, keepdims=True), 1e-12)
    pa = np.einsum("mnkd,mcd->mnkc", axes, ra)  # (m, n, axis, corner)
    pb = np.einsum("mnkd,ncd->mnkc", axes, rb)
    overlap = (np.minimum(pa.max(-1), pb.max(-1)) - np.maximum(pa.min(-1), pb.min(-1)))
    depth = overlap.min(-1)  # > 0 on every axis: they overlap by the least of them
    inside = depth > 0.0
    best = float(-depth[inside].max()) if inside.any() else np.inf
    # apart: a vertex of one to an edge of the other, both ways
    ea0, ea1 = A, np.roll(A, -1, axis=2)
    eb0, eb1 = B, np.roll(B, -1, axis=2)
    d_ab = _point_segment(A[:, :, :, None], eb0[:, :, None], eb1[:, :, None]).min(axis=(2, 3))
    d_ba = _point_segment(B[:, :, :, None], ea0[:, :, None], ea1[:, :, None]).min(axis=(2, 3))
    apart = np.minimum(d_ab, d_ba)[~inside]
    return min(best, float(apart.min())) if apart.size else best


def body_distance_mm(chain_a: np.ndarray, chain_b: np.ndarray, width_mm: float) -> float:
    """The signed distance (mm) between two bodies' link rectangles (module doc)."""
    return rectangles_distance_mm(link_rectangles(chain_a, width_mm),
                                  link_rectangles(chain_b, width_mm))


def min_body_distance_mm(chains_a: Sequence[np.ndarray], chains_b: Sequence[np.ndarray],
                         width_mm: float) -> tuple[float, int]:
    """The least body distance over pairs of samples taken at the same instants (the
    ``k``-th chain of each): (distance mm, the sample it was at). Samples whose bodies'
    bounding circles are farther apart than the least distance found so far are skipped
    (their distance is at least the gap between the circles)."""
    if len(chains_a) != len(chains_b) or len(chains_a) == 0:
        raise SimulationError(f"{len(chains_a)} and {len(chains_b)} samples: need as many "
                              "of each, at least one")
    best, at = np.inf, -1
    a = np.asarray(chains_a, dtype=float)
    b = np.asarray(chains_b, dtype=float)
    ca, cb = a.mean(axis=1), b.mean(axis=1)
    reach = 0.5 * width_mm
    ra = np.linalg.norm(a - ca[:, None], axis=2).max(axis=1) + reach
    rb = np.linalg.norm(b - cb[:, None], axis=2).max(axis=1) + reach
    bound = np.linalg.norm(ca - cb, axis=1) - ra - rb
    for k in np.argsort(bound):
        if bound[k] >= best:
            break
        d = body_distance_mm(a[k], b[k], width_mm)
        if d < best:
            best, at = d, int(k)
    return float(best), at
