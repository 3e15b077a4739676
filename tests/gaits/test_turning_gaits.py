"""The turning gaits of gaits.turning: the registry's contract, the joints within the limits
at the top of each range, the symmetries that decide their shape (mirror, planar Omega Turn,
which wave of frequency turning is the faster)."""

from __future__ import annotations

import dataclasses
import inspect
import math

import numpy as np
import pytest

from gaits import serpenoid, turning
from gaits.engine import GaitCommand, GaitEngine
from gaits.errors import SnakectlError
from gaits.fit import fit_curve, fit_sigma_mm
from gaits.names import GAITS, MAPPED_GAITS, TURNING_GAITS, Gait
from gaits.registry import SPECS, get_gait
from gaits.table_store import tables_for
from gaits.timing import LIMIT_FRACTION, chain_params, phase_peaks

NEW = (Gait.OMEGA, Gait.CMU_TURN, Gait.CONICAL_SIDEWINDING, Gait.FREQUENCY_TURNING)


def test_the_four_names_and_the_plan_codes_of_the_first_two():
    assert [str(g) for g in NEW] == ["omega", "cmu-turn", "conical-sidewinding",
                                     "frequency-turning"]
    # a plan's waypoint table stores GAITS.index: the first gaits keep their codes
    assert GAITS[:2] == (Gait.TIP, Gait.RECTILINEAR) == MAPPED_GAITS
    assert set(TURNING_GAITS) == {Gait.TIP, *NEW}
    assert set(SPECS) == set(GAITS)


@pytest.mark.parametrize("gait", NEW)
def test_registry_contract(gait, robot):
    spec = get_gait(str(gait))
    assert spec.name is gait and spec.parameter == "amplitude_rad" and spec.unit == "rad"
    assert 0.0 < spec.limit < math.pi / 2
    p = spec.make_shape(0.5 * spec.limit, robot)
    assert spec.period_s(spec.with_period(p, 7.0)) == 7.0
    with pytest.raises(ValueError):
        spec.make_shape(1.01 * spec.limit, robot)
    # the sources are cited where the gaits are defined
    doc = turning.__doc__ or ""
    assert spec.title.split()[0].lower() in doc.lower()
    for source in ("IROS 2020", "snakelib_ros2", "turn_in_place.py", "conical_sidewinding.py",
                   "snake_params.yaml", "ICRA 2013", "ICRA 2015", "PNAS 2015"):
        assert source in doc


@pytest.mark.parametrize("gait", NEW)
def test_joints_within_the_limits_at_the_top_of_the_range(gait, robot):
    """At ±limit and the robot's period: positions inside the joint range, rates within the
    timing's share of the velocity, acceleration and jerk limits; the fit is exact."""
    spec = get_gait(str(gait))
    for a in (spec.limit, -spec.limit):
        p = chain_params(spec, a, robot)
        peaks = phase_peaks(spec, p, robot).max(axis=1) / p.period_s ** np.arange(1, 4)
        lims = np.array([robot.velocity_limits_rad_s.min(),
                         robot.acceleration_limits_rad_s2.min(), robot.jerk_limits_rad_s3.min()])
        assert np.all(peaks <= LIMIT_FRACTION * lims * (1 + 1e-6)), (a, peaks, lims)
        assert p.period_s >= spec.paper_period_s
        sigma = fit_sigma_mm(robot)
        for k in range(0, 100, 7):
            t = p.period_s * k / 100
            q = serpenoid.joint_angles(t, p)
            assert np.all(np.abs(q) < robot.position_limits_rad)
            fit = fit_curve(spec.body_curve(t, p, sigma), robot)
            assert not fit.saturated
            assert fit.fit_error_mm < 1e-6
            np.testing.assert_allclose(fit.q_rad, q, atol=1e-9)


@pytest.mark.parametrize("gait", NEW)
def test_negative_amplitude_is_the_mirror_image(gait, robot):
    spec = get_gait(str(gait))
    p, m = spec.make_shape(0.3, robot), spec.make_shape(-0.3, robot)
    yaw = robot.is_yaw
    for t in np.linspace(0.0, p.period_s, 11):
        q, qm = serpenoid.joint_angles(t, p), serpenoid.joint_angles(t, m)
        np.testing.assert_allclose(qm[yaw], -q[yaw], atol=1e-15)
        np.testing.assert_allclose(qm[~yaw], q[~yaw], atol=1e-15)
    np.testing.assert_array_equal(serpenoid.joint_angles(0.4, spec.make_shape(0.0, robot)), 0.0)


def test_omega_turn_is_planar(robot):
    p = chain_params(get_gait("omega"), 0.4, robot)
    for t in np.linspace(0.0, p.period_s, 37):
        q = serpenoid.joint_angles(t, p)
        assert np.all(q[~robot.is_yaw] == 0.0) and np.abs(q[robot.is_yaw]).max() > 0.1
        curve = get_gait("omega").body_curve(t, p, fit_sigma_mm(robot))
        np.testing.assert_allclose(curve.xyz_mm[:, 2], 0.0, atol=1e-9)
        assert curve.contact.all()


def test_frequency_turning_has_the_horizontal_wave_fast(robot):
    """With the vertical wave at twice the frequency, half a cycle later the yaw joints have
    changed sign and the pitch joints not: the mirror image, so a cycle's two halves would
    cancel. The gait's horizontal wave is the fast one, and its half cycle is no mirror."""
    def half_cycle_is_mirror(template: serpenoid.Template) -> bool:
        p = dataclasses.replace(get_gait("frequency-turning").make_shape(0.5, robot),
                                template=template)
        yaw = robot.is_yaw
        for t in np.linspace(0.0, p.period_s, 13):
            q, h = serpenoid.joint_angles(t, p), serpenoid.joint_angles(t + p.period_s / 2, p)
            if not (np.allclose(h[yaw], -q[yaw]) and np.allclose(h[~yaw], q[~yaw])):
                return False
        return True

    slow_vertical = turning.FREQUENCY_TURNING
    fast_vertical = serpenoid.Template(
        yaw=tuple(dataclasses.replace(w, cycles=1) for w in slow_vertical.yaw),
        pitch=tuple(dataclasses.replace(w, cycles=2) for w in slow_vertical.pitch))
    assert half_cycle_is_mirror(fast_vertical)
    assert not half_cycle_is_mirror(slow_vertical)
    assert [w.cycles for w in slow_vertical.yaw] == [2]
    assert [w.cycles for w in slow_vertical.pitch] == [1]


def test_cmu_turn_flips_its_offset_on_the_tail_half(robot):
    p = get_gait("cmu-turn").make_shape(0.5, robot)
    n = robot.joint_count
    pitch = np.flatnonzero(~robot.is_yaw)
    # delta on the head half, -delta on the tail half: at t = 0 the pitch joint i is
    # A sin(nu·i ± delta)
    q = serpenoid.joint_angles(0.0, p)
    for i in pitch:
        d = turning.CMU_DELTA_RAD * (-1.0 if i < n / 2 else 1.0)
        assert q[i] == pytest.approx(0.5 * math.sin(turning.CMU_RAD_PER_JOINT * i + d))


def test_conical_sidewinding_amplitude_grows_along_the_body(robot):
    p = get_gait("conical-sidewinding").make_shape(0.5, robot)
    ts = np.linspace(0.0, p.period_s, 400, endpoint=False)
    peak = np.abs(np.array([serpenoid.joint_angles(t, p) for t in ts])).max(axis=0)
    for axis in (robot.is_yaw, ~robot.is_yaw):
        assert np.all(np.diff(peak[axis]) > 0)  # tail to head
    # linear in the joint's place: ±taper at the tail and head joints
    u = np.linspace(-1.0, 1.0, robot.joint_count)
    np.testing.assert_allclose(peak, 0.5 * (1 + turning.CONICAL_TAPER * u), rtol=1e-3)


def test_tables_default_to_the_gaits_with_maps():
    """The daemon builds the tables of the gaits it can track (a few seconds each)."""
    assert inspect.signature(tables_for).parameters["gaits"].default == MAPPED_GAITS


class _Still:
    """A stand-in table (the engine reads only joint_targets_and_rates): the straight body."""

    def joint_targets_and_rates(self, param: float, phase: float
                                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        z = np.zeros(12)
        return z, z, z


def test_an_engine_refuses_a_gait_it_has_no_table_for_and_says_which_it_has(robot):
    engine = GaitEngine(robot, {Gait.TIP: _Still(), Gait.RECTILINEAR: _Still()})
    assert engine.gaits == (Gait.TIP, Gait.RECTILINEAR)
    with pytest.raises(SnakectlError, match=r"'omega'.*tip, rectilinear"):
        engine.command(GaitCommand("omega", 0.2), 0.0)
    assert engine.update(0.0).gait is None  # nothing was queued
