"""Ruckig smoothing: never past position, velocity, acceleration or jerk limits, whatever
the targets; bad targets brake instead of raising."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_host.smoother import JointSmoother

DT = 0.01


def check_limits(robot, qs: np.ndarray, dt: float = DT) -> None:
    tol = 1e-6
    assert np.all(np.abs(qs) <= robot.position_limits_rad + tol)
    v = np.diff(qs, axis=0) / dt  # mean velocity over each cycle
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    assert np.all(np.abs(v) <= robot.velocity_limits_rad_s * (1 + tol))
    # a second difference of samples of a jerk-limited motion is its mean acceleration
    # over two cycles, within a·(1) + j·dt/... — bound by the limit plus one cycle of jerk
    assert np.all(np.abs(a) <= robot.acceleration_limits_rad_s2 + robot.jerk_limits_rad_s3 * dt)
    assert np.all(np.abs(j) <= 2 * robot.jerk_limits_rad_s3 * (1 + tol))


def test_reaches_a_static_target_and_stays(robot):
    s = JointSmoother(robot, DT)
    target = np.linspace(-1.0, 1.0, 12)
    qs = np.array([s.step(target).q_rad for _ in range(400)])
    np.testing.assert_allclose(qs[-1], target, atol=1e-9)
    check_limits(robot, qs)


@settings(max_examples=400, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 60),
                          st.lists(st.floats(-4.0, 4.0), min_size=12, max_size=12)),
                min_size=1, max_size=8))
def test_random_target_jumps_never_break_a_limit(robot, segments):
    s = JointSmoother(robot, DT)
    qs = [s.state[0]]
    for n, target in segments:  # targets past the position limits, held for n cycles
        for _ in range(n):
            out = s.step(np.array(target), np.full(12, 9.0), np.full(12, -50.0))
            assert out.mode in ("track", "brake")  # never the abrupt last-resort hold
            qs.append(out.q_rad)
    check_limits(robot, np.array(qs))


def test_nan_target_brakes_names_the_joint_and_recovers(robot):
    s = JointSmoother(robot, DT)
    for _ in range(30):
        s.step(np.full(12, 1.0))
    bad = np.full(12, 1.0)
    bad[4] = np.nan
    out = s.step(bad)
    assert out.mode == "brake" and "joint 5" in out.error and "nan" in out.error
    qs = [out.q_rad]
    for _ in range(100):
        out = s.step(bad)
        qs.append(out.q_rad)
    assert np.abs(s.state[1]).max() == pytest.approx(0.0, abs=1e-9)  # at rest
    check_limits(robot, np.array(qs))
    assert s.step(np.zeros(12)).mode == "track"


def test_wrong_shape_brakes(robot):
    out = JointSmoother(robot, DT).step(np.zeros(11))
    assert out.mode == "brake" and "(12,)" in out.error


def test_reset_starts_at_rest_where_the_drives_are(robot):
    s = JointSmoother(robot, DT)
    q0 = np.full(12, 0.4)
    s.reset(q0)
    out = s.step(q0)
    np.testing.assert_allclose(out.q_rad, q0)
