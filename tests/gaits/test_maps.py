"""Control-to-action maps: parity fits recover known polynomials, the inverse saturates, bad
maps are refused naming the field, and the provisional paper map has the paper's numbers."""

from __future__ import annotations

import copy
import csv
import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gaits.errors import ConfigError, SnakectlError
from gaits.maps import (
    SCHEMA,
    ControlToActionMap,
    ControlToActionMapError,
    GaitMaps,
    fit_from_points,
    linear_maps,
)
from sim.validation import PAPER_POINTS_FILE as PAPER_POINTS
from snakectl.mapfiles import DEFAULT_MAPS, load_gait_maps
from tests.support import PAPER_MAPS


def test_parity_fit_recovers_known_polynomial():
    a = np.linspace(-120, 120, 25)
    x = 2.0 + 3e-4 * a**2
    y = 0.01 * a - 1e-6 * a**3
    w = 0.04 * a
    fit = fit_from_points(a, np.stack([x, y, w], 1), {"x": 2, "y": 3, "omega": 1})
    np.testing.assert_allclose(fit["x"], [2.0, 0.0, 3e-4], atol=1e-12)
    np.testing.assert_allclose(fit["y"], [0.0, 0.01, 0.0, -1e-6], atol=1e-12)
    np.testing.assert_allclose(fit["omega"], [0.0, 0.04], atol=1e-12)


def test_parity_fit_ignores_the_wrong_parity():
    a = np.linspace(-100, 100, 21)
    # ω with an intercept: an odd fit keeps only the slope (mirror symmetry)
    fit = fit_from_points(a, np.stack([0 * a, 0 * a, 0.5 + 0.03 * a], 1))
    assert fit["omega"] == pytest.approx([0.0, 0.03])


def test_evaluate_range_and_inverse():
    m = linear_maps().tip
    assert m.evaluate(100.0)[2] == pytest.approx(3.82)
    lo, hi = m.omega_range()
    assert (lo, hi) == pytest.approx((-0.0382 * 120, 0.0382 * 120))
    assert m.inverse_omega(1.91) == pytest.approx(50.0)
    assert m.inverse_omega(100.0) == 120.0 and m.inverse_omega(-100.0) == -120.0
    rl = linear_maps().rectilinear
    assert rl.inverse_omega(-1696.7e-3) == pytest.approx(1e-3)
    assert rl.inverse_omega(50.0) == pytest.approx(-1.5e-3)  # decreasing ω: saturates low


def test_inverse_of_nonlinear_monotone_fit():
    a = np.linspace(-120, 120, 25)
    w = 0.03 * a + 2e-6 * a**3
    m = ControlToActionMap.from_points("tip", a, np.stack([0 * a, 0 * a, w], 1), "test",
                                       degrees={"omega": 3})
    for target in (-5.0, 0.3, 4.0):
        assert m.omega(m.inverse_omega(target)) == pytest.approx(target, abs=1e-9)


def test_non_monotone_fit_refuses_inverse():
    a = np.linspace(-120, 120, 25)
    w = 0.05 * a - 1e-5 * a**3  # turns at |Ā| ≈ 40.8 mm
    m = ControlToActionMap.from_points("tip", a, np.stack([0 * a, 0 * a, w], 1), "test",
                                       degrees={"omega": 3})
    with pytest.raises(ControlToActionMapError, match="strictly monotone"):
        m.inverse_omega(1.0)


def test_mapping_round_trip():
    maps = linear_maps()
    data = json.loads(json.dumps(maps.to_mapping()))
    back = GaitMaps.from_mapping(data)
    assert back.to_mapping() == maps.to_mapping()
    assert back.tip.schema == SCHEMA


@pytest.mark.parametrize("mutate, key", [
    (lambda d: d.__setitem__("schema", "x/2"), "schema"),
    (lambda d: d.__setitem__("gait", "slither"), "gait"),
    (lambda d: d["parameter"].__setitem__("name", "curvature_per_mm"), "parameter.name"),
    (lambda d: d["parameter"].__setitem__("max", 500), "parameter"),
    (lambda d: d["points"][2].__setitem__("xi_omega_deg_s", float("nan")),
     "points[2].xi_omega_deg_s"),
    (lambda d: d["fit"].__setitem__("omega", []), "fit.omega"),
    (lambda d: d["fit"].__setitem__("x", ["a"]), "fit.x"),
    (lambda d: d.__setitem__("inverse", {"omega": {"kind": "table"}}), "inverse.omega.kind"),
    (lambda d: d.__setitem__("model", ""), "model"),
])
def test_bad_map_names_field(mutate, key):
    d = copy.deepcopy(linear_maps().tip.to_mapping())
    mutate(d)
    with pytest.raises(ControlToActionMapError) as info:
        ControlToActionMap.from_mapping(d, source="tip.json")
    assert info.value.key == key and str(info.value).startswith("tip.json: ")
    assert isinstance(info.value, ConfigError) and isinstance(info.value, SnakectlError)


def test_the_default_maps_are_the_robots_own():
    """``snakectl plan`` without --maps plans with the maps of the world the simulated robot
    runs in by default (the rigid-body world, MuJoCo), and each world's maps are swept in
    that world, at the robot's own gait timing."""
    from gaits.registry import get_gait
    from gaits.timing import chain_params
    from sim.world import DEFAULT_WORLD, World
    from snakectl.config import WORLD_MAP_FILES, load_robot

    robot = load_robot()
    assert DEFAULT_WORLD == "mujoco" and DEFAULT_MAPS == WORLD_MAP_FILES["mujoco"]
    assert load_gait_maps().rectilinear.model_parameters["body_model"] == "mujoco"
    for world, model in ((World.MUJOCO, "mujoco"), (World.ARTICULATED, "articulated")):
        maps = load_gait_maps(WORLD_MAP_FILES[world])
        for m in (maps.tip, maps.rectilinear):
            assert m.model_parameters["body_model"] == model
            spec = get_gait(m.gait)
            assert m.period_s == pytest.approx(
                spec.period_s(chain_params(spec, 0.0, robot)))


def test_provisional_paper_map_has_the_paper_numbers():
    maps = load_gait_maps(PAPER_MAPS)
    for m in (maps.tip, maps.rectilinear):
        assert m.model.startswith("paper: Gazebo regression (provisional")
    # Φ^TiP fitted from the paper's Gazebo points: 5.3 mm/s, ω = +0.0382·Ā
    # (docs/design.md#3-the-sign-of-the-turn-rate-maps)
    assert maps.tip.evaluate(0.0)[0] == pytest.approx(5.3, abs=0.05)
    assert maps.tip.fit["omega"][1] == pytest.approx(0.0382, abs=5e-5)
    assert maps.tip.omega(100.0) > 0
    assert maps.rectilinear.evaluate(1e-3) == pytest.approx((36.0, 0.0, -1.6967))


def test_provisional_map_points_are_the_csv_gazebo_points():
    with PAPER_POINTS.open(newline="", encoding="utf-8") as f:
        rows = [r for r in csv.DictReader(f) if r["source"] == "gazebo"]
    assert len(rows) == 31  # Ā = −150 … 150 mm by 10
    pts = load_gait_maps(PAPER_MAPS).tip.points
    assert [p[0] for p in pts] == [float(r["A_bar_mm"]) for r in rows]
    assert [p[3] for p in pts] == [float(r["xi_omega_deg_per_s"]) for r in rows]


def test_the_commands_default_to_the_paper_points_the_package_ships():
    """snakectl sweep --plot and snakectl validate read the paper's points from the sim
    package's data (declared as package data, so an installation has them too), not from
    a folder outside the repository."""
    import tomllib

    import sim
    from snakectl.commands._sim_common import read_paper_points

    assert PAPER_POINTS.parent.parent == Path(sim.__file__).resolve().parent
    pyproject = tomllib.loads((Path(sim.__file__).resolve().parents[1] / "pyproject.toml"
                               ).read_text(encoding="utf-8"))
    assert "data/*.csv" in pyproject["tool"]["setuptools"]["package-data"]["sim"]
    points = read_paper_points()
    assert {k: len(v) for k, v in points.items()} == {
        "shape_centric_model": 31, "gazebo": 31, "physical_robot": 12}  # the README's table
    with PAPER_POINTS.open(newline="", encoding="utf-8") as f:
        robot_rows = [r for r in csv.DictReader(f) if r["source"] == "physical_robot"]
    assert [p["param"] for p in points["physical_robot"]] == [
        float(r["A_bar_mm"]) for r in robot_rows]


def test_map_directory_and_bad_file(tmp_path):
    maps = linear_maps()
    (tmp_path / "tip.json").write_text(json.dumps(maps.tip.to_mapping()))
    (tmp_path / "rectilinear.json").write_text(json.dumps(maps.rectilinear.to_mapping()))
    assert load_gait_maps(tmp_path).to_mapping() == maps.to_mapping()
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(ControlToActionMapError, match="not valid JSON"):
        load_gait_maps(bad)
    swapped = {"schema": "snakectl.control_to_action_maps/1",
               "tip": maps.rectilinear.to_mapping(), "rectilinear": maps.tip.to_mapping()}
    with pytest.raises(ControlToActionMapError, match=r"tip\.gait"):
        GaitMaps.from_mapping(swapped)


@settings(max_examples=200, deadline=None)
@given(slope=st.floats(0.005, 0.1), cubic=st.floats(0.0, 5e-6),
       sign=st.sampled_from([-1.0, 1.0]), target=st.floats(-20.0, 20.0))
def test_inverse_is_the_saturated_inverse(slope, cubic, sign, target):
    """For any monotone odd ω fit: ω(inverse(ω*)) = ω* inside the range, the limit outside."""
    a = np.linspace(-120, 120, 13)
    w = sign * (slope * a + cubic * a**3)
    m = ControlToActionMap.from_points("tip", a, np.stack([0 * a, 0 * a, w], 1), "test",
                                       degrees={"omega": 3})
    lo, hi = m.omega_range()
    p = m.inverse_omega(target)
    assert -120.0 <= p <= 120.0
    if lo <= target <= hi:
        assert m.omega(p) == pytest.approx(target, abs=1e-6)
    else:
        assert p == (120.0 if (target > hi) == (sign > 0) else -120.0)


def test_mujoco_set_holds_every_turning_gait_each_turning_the_way_its_sign_says():
    """maps/mujoco.json carries the sweeps of the other turning gaits: each map's ω has the
    sign of its amplitude (positive a turns counter-clockwise, as the gaits' docs say) and its
    points lie inside the gait's limits; Turn-in-Place and Rectilinear are the sweeps' own."""
    from gaits.maps import OTHER_TURNING_GAITS
    from gaits.registry import get_gait
    from snakectl.config import REPO_ROOT

    maps = load_gait_maps(REPO_ROOT / "maps" / "mujoco.json")
    assert maps.gaits[:2] == ("tip", "rectilinear")
    assert set(maps.gaits[2:]) == set(OTHER_TURNING_GAITS)
    for g in OTHER_TURNING_GAITS:
        m = maps.for_gait(g)
        lim = get_gait(g).limit
        assert (m.param_min, m.param_max) == (-lim, lim)
        assert max(abs(p[0]) for p in m.points) == pytest.approx(lim)
        assert m.omega(lim) > 0 > m.omega(-lim)
        m.check_omega_monotone()
        sweep = json.loads((REPO_ROOT / "maps" / f"{g}_mujoco.json").read_text("utf-8"))
        assert ControlToActionMap.from_mapping(sweep) == m


def test_map_set_round_trips_its_turning_maps_and_refuses_a_stranger():
    base = linear_maps()
    omega = ControlToActionMap.from_points(
        "omega", [-0.4, 0.0, 0.4], [[1.0, -2.0, -1.0], [0.0, 0.0, 0.0], [1.0, 2.0, 1.0]],
        "test")
    maps = GaitMaps.of(base.tip, base.rectilinear, turning=[omega])
    back = GaitMaps.from_mapping(json.loads(json.dumps(maps.to_mapping())))
    assert back == maps and back.for_gait("omega").omega(0.4) == pytest.approx(1.0)
    assert GaitMaps.from_mapping(base.to_mapping()).gaits == ("tip", "rectilinear")
    with pytest.raises(ControlToActionMapError, match="no control-to-action map"):
        base.for_gait("omega")
    doc = maps.to_mapping()
    doc["omegaa"] = doc.pop("omega")
    with pytest.raises(ControlToActionMapError, match="omegaa"):
        GaitMaps.from_mapping(doc)
    with pytest.raises(ControlToActionMapError, match="must be one of"):
        GaitMaps.of(base.tip, base.rectilinear, turning=[base.rectilinear])
