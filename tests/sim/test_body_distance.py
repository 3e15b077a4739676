"""The distance between two robots' link rectangles (sim/body_distance.py): known answers on
known geometry, and a brute-force check on random bodies."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.body_distance import body_distance_mm, link_rectangles, min_body_distance_mm
from sim.errors import SimulationError

W = 60.0  # the body's width, mm


def straight(x: float, y: float, th: float, length: float = 800.0, n: int = 14) -> np.ndarray:
    s = np.linspace(-0.5 * length, 0.5 * length, n)
    return np.stack([x + s * math.cos(th), y + s * math.sin(th)], axis=1)


A = straight(0.0, 0.0, 0.0)


@pytest.mark.parametrize(("other", "expected"), [
    (straight(0.0, 200.0, 0.0), 200.0 - W),  # side by side: centre lines 200 apart
    (straight(0.0, 530.0, math.pi / 2), 100.0),  # a T: B's tail end 130 from A's axis
    (straight(900.0, 0.0, 0.0), 100.0),  # nose to tail, 100 mm between the ends
    (straight(0.0, 0.0, math.pi / 2), -W),  # crossed at the middle: overlapping by a width
    (straight(0.0, 40.0, 0.0), -(W - 40.0)),  # side by side, 20 mm into each other
])
def test_known_distances(other: np.ndarray, expected: float) -> None:
    assert body_distance_mm(A, other, W) == pytest.approx(expected, abs=1e-6)
    assert body_distance_mm(other, A, W) == pytest.approx(expected, abs=1e-6)  # symmetric


def test_a_corner_to_a_corner() -> None:
    """B turned 45° with a corner of its rectangle pointing at A's corner: the distance is
    between the two corners, not the axes."""
    r = 0.5 * W * math.sqrt(2.0)  # centre of a 60-wide link to its corner when turned 45°
    b = straight(400.0 + 50.0 / math.sqrt(2.0) + 400.0 / math.sqrt(2.0),
                 30.0 + 50.0 / math.sqrt(2.0) + 400.0 / math.sqrt(2.0), math.pi / 4)
    d = body_distance_mm(A, b, W)
    assert 0.0 < d < 50.0 + r  # nearer than the axes' ends, farther than touching


def test_rigid_motion_leaves_it_unchanged() -> None:
    rng = np.random.default_rng(3)
    a = np.cumsum(rng.uniform(-60, 60, (14, 2)), axis=0)
    b = np.cumsum(rng.uniform(-60, 60, (14, 2)), axis=0) + np.array([350.0, 80.0])
    c, s = math.cos(1.1), math.sin(1.1)
    rot = np.array([[c, -s], [s, c]])
    moved = [p @ rot.T + np.array([1234.0, -567.0]) for p in (a, b)]
    assert body_distance_mm(*moved, W) == pytest.approx(body_distance_mm(a, b, W), abs=1e-6)


def _dense(rects: np.ndarray, n: int = 40) -> np.ndarray:
    """Points filling each rectangle (its corners' bilinear blend), n × n a rectangle."""
    u = np.linspace(0.0, 1.0, n)
    uu, vv = np.meshgrid(u, u)
    c0, c1, c2, c3 = (rects[:, k][:, None, None] for k in range(4))
    pts = ((1 - uu)[..., None] * (1 - vv)[..., None] * c0 + uu[..., None] * (1 - vv)[..., None]
           * c1 + uu[..., None] * vv[..., None] * c2 + (1 - uu)[..., None] * vv[..., None] * c3)
    return pts.reshape(-1, 2)


def test_against_brute_force_on_bent_bodies() -> None:
    """Separated bent bodies: the distance is the least distance between points filling the
    rectangles (to within the filling's spacing)."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(11)
    for k in range(6):
        ang_a = np.cumsum(rng.uniform(-0.3, 0.3, 13))
        ang_b = np.cumsum(rng.uniform(-0.3, 0.3, 13)) + rng.uniform(0, 2 * math.pi)
        a = np.vstack([[0.0, 0.0], np.cumsum(61.5 * np.stack([np.cos(ang_a),
                                                               np.sin(ang_a)], 1), 0)])
        b = np.vstack([[0.0, 0.0], np.cumsum(61.5 * np.stack([np.cos(ang_b),
                                                               np.sin(ang_b)], 1), 0)])
        b += np.array([200.0 + 60.0 * k, 250.0])
        d = body_distance_mm(a, b, W)
        if d <= 0.0:
            continue
        pa, pb = _dense(link_rectangles(a, W)), _dense(link_rectangles(b, W))
        brute = float(cKDTree(pb).query(pa)[0].min())
        assert d <= brute + 1e-6  # never more than a pair of points shows
        assert brute - d < 2.0  # the filling's spacing: 61.5 / 39 ≈ 1.6 mm along a link


def test_the_least_over_samples_and_where() -> None:
    far = [straight(0.0, 2000.0 - 100.0 * k, 0.0) for k in range(10)]  # B comes nearer...
    far += [straight(0.0, 1000.0 + 100.0 * k, 0.0) for k in range(10)]  # ... and goes
    a = [A] * len(far)
    d, at = min_body_distance_mm(a, far, W)
    brute = min(body_distance_mm(x, y, W) for x, y in zip(a, far, strict=True))
    assert d == pytest.approx(brute) and d == pytest.approx(1000.0 - W)
    assert far[at][0, 1] == pytest.approx(1000.0)


def test_bad_input_is_refused() -> None:
    with pytest.raises(SimulationError, match="shape"):
        link_rectangles(np.zeros((1, 2)), W)
    with pytest.raises(SimulationError, match="samples"):
        min_body_distance_mm([A], [A, A], W)
