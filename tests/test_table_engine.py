"""Joint tables against the direct fit, and the gait engine's switching contract."""

from __future__ import annotations

import numpy as np
import pytest

from gaits.engine import GaitCommand, GaitEngine, TimeError
from gaits.errors import GaitParameterError
from gaits.fit import fit_curve, fit_sigma_mm
from gaits.registry import UnknownGaitError, get_gait
from gaits.table import table_for

#: the control path may differ from the exact fit by at most this (1°)
TABLE_TOLERANCE_RAD = np.radians(1.0)


@pytest.fixture(scope="module")
def tables(robot):
    return {g: table_for(g, robot) for g in ("tip", "rectilinear")}


@pytest.mark.parametrize("gait", ["tip", "rectilinear"])
def test_table_reproduces_the_direct_fit(robot, tables, gait):
    spec = get_gait(gait)
    table = tables[gait]
    sigma = fit_sigma_mm(robot)
    rng = np.random.default_rng(11)
    for _ in range(60):
        value = rng.uniform(-spec.limit, spec.limit)
        phase = rng.uniform()
        params = spec.make_params(value, robot, True)
        exact = fit_curve(spec.body_curve(phase * params.period_s, params, sigma), robot).q_rad
        assert np.abs(table.joint_targets(value, phase) - exact).max() <= TABLE_TOLERANCE_RAD


@pytest.mark.parametrize("gait", ["tip", "rectilinear"])
def test_table_is_periodic_and_continuous_in_phase(tables, gait):
    table = tables[gait]
    value = 0.7 * get_gait(gait).limit
    a = table.joint_targets(value, 1.0 - 1e-9)
    b = table.joint_targets(value, 0.0)
    np.testing.assert_allclose(a, b, atol=1e-6)
    phases = np.linspace(0, 1, 2001)
    q = np.array([table.joint_targets(value, p) for p in phases])
    assert np.abs(np.diff(q, axis=0)).max() < 0.02  # no jumps between 0.5 ‰ steps of phase


def test_table_refuses_parameters_outside_its_grid(tables):
    with pytest.raises(ValueError, match="outside the table"):
        tables["tip"].joint_targets(130.0, 0.1)


def _engine(robot, tables, blend_s=0.5):
    return GaitEngine(robot, tables, blend_s=blend_s)


def test_idle_engine_holds_the_straight_body(robot, tables):
    e = _engine(robot, tables)
    out = e.update(0.0)
    assert out.gait is None and np.all(out.q_rad == 0.0)


def test_first_command_starts_now_and_follows_the_table(robot, tables):
    e = _engine(robot, tables)
    e.command(GaitCommand("TiP", 80.0), 1.0)
    out = e.update(1.0)
    assert out.gait == "tip" and out.phase == pytest.approx(0.0)
    out = e.update(1.0 + 2.5)
    assert not out.blending and out.phase == pytest.approx(0.5)
    np.testing.assert_allclose(out.q_rad, tables["tip"].joint_targets(80.0, 0.5))


def test_switch_waits_for_the_cycle_boundary_and_stays_continuous(robot, tables):
    e = _engine(robot, tables)
    e.command(GaitCommand("tip", 100.0), 0.0)
    ts = np.arange(0.0, 9.0, 0.001)
    qs, gaits = [], []
    for t in ts:
        if abs(t - 1.0) < 1e-9:
            e.command(GaitCommand("RL", 1e-3), t)
        out = e.update(t)
        qs.append(out.q_rad)
        gaits.append(out.gait)
    gaits = np.array(gaits)
    assert np.all(gaits[ts < 5.0 - 1e-9] == "tip")  # the Turn-in-Place cycle runs to its end
    assert np.all(gaits[ts >= 5.0] == "rectilinear")
    jumps = np.abs(np.diff(np.array(qs), axis=0)).max()
    assert jumps < 0.02  # rad per ms: continuous through the switch and the blend
    # after the blend: the Rectilinear table, 0.75 s into its cycle
    period = get_gait("RL").make_params(1e-3, robot, True).period_s
    i = int(np.argmin(np.abs(ts - 5.75)))
    np.testing.assert_allclose(qs[i], tables["rectilinear"].joint_targets(1e-3, 0.75 / period),
                               atol=1e-9)


def test_amplitude_changes_take_effect_at_the_next_cycle(robot, tables):
    e = _engine(robot, tables)
    e.command(GaitCommand("tip", 40.0), 0.0)
    e.update(0.1)
    e.command(GaitCommand("tip", -90.0), 0.2)
    assert e.update(4.9).param == 40.0
    out = e.update(5.0 + 2.5)
    assert out.param == -90.0 and out.cycle == 0 and out.phase == pytest.approx(0.5)


def test_cycles_are_counted_and_stop_returns_to_straight(robot, tables):
    e = _engine(robot, tables)
    e.command(GaitCommand("tip", 60.0), 0.0)
    assert e.update(12.6).cycle == 2
    e.command(None, 12.7)
    out = e.update(14.9)
    assert out.gait == "tip"
    out = e.update(15.0 + 0.6)
    assert out.gait is None and np.all(out.q_rad == 0.0)


def test_bad_commands_are_refused_and_change_nothing(robot, tables):
    e = _engine(robot, tables)
    e.command(GaitCommand("tip", 50.0), 0.0)
    e.update(1.0)
    with pytest.raises(GaitParameterError, match="120"):
        e.command(GaitCommand("tip", 500.0), 1.1)
    with pytest.raises(GaitParameterError):
        e.command(GaitCommand("tip", float("nan")), 1.2)
    with pytest.raises(UnknownGaitError, match="'sidewind'"):
        e.command(GaitCommand("sidewind", 1.0), 1.3)
    out = e.update(6.0)
    assert out.gait == "tip" and out.param == 50.0


def test_time_must_be_finite_and_not_go_back(robot, tables):
    e = _engine(robot, tables)
    e.update(2.0)
    with pytest.raises(TimeError, match="earlier"):
        e.update(1.0)
    with pytest.raises(TimeError, match="not finite"):
        e.update(float("nan"))


def test_engine_rates_are_the_derivatives_of_its_targets(robot, tables):
    """Velocity and acceleration fed to the smoother must be those of the positions."""
    def run(ts):
        e = _engine(robot, tables)
        e.command(GaitCommand("RL", 5e-4), 0.0)
        return [e.update(t) for t in ts]

    h = 1e-4
    for t in (0.123, 0.31, 1.777):  # inside the blend, and after it (not on a table knot)
        a, b, c = (run([s])[0] for s in (t - h, t, t + h))  # fresh engines: time is monotonic
        np.testing.assert_allclose(b.qd_rad_s, (c.q_rad - a.q_rad) / (2 * h), atol=2e-3)
        np.testing.assert_allclose(b.qdd_rad_s2, (c.q_rad - 2 * b.q_rad + a.q_rad) / h**2,
                                   atol=0.5)
