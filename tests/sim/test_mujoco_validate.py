"""``snakectl validate``: the table's contract, the paper's points as shipped, mirror symmetry."""

from __future__ import annotations

import csv
import json

import pytest

from sim.validation import PAPER_POINTS_FILE as POINTS
from snakectl.cli import main

# one worker builds the module's table once (pytest-xdist, --dist loadgroup); no warm-up
# cycle: the contract and the mirror hold from the first cycle (the sweep's own tests check
# the warm-up)
pytestmark = [pytest.mark.mujoco, pytest.mark.xdist_group("mujoco_validate")]


@pytest.fixture(scope="module")
def table(tmp_path_factory) -> dict:
    out = tmp_path_factory.mktemp("validate") / "v.png"
    import io
    from contextlib import redirect_stdout

    buf = io.StringIO()
    with redirect_stdout(buf):
        rc = main(["validate", "--models", "continuous,mujoco", "--cycles", "2", "--warmup",
                   "0", "--engine", "serial", "--paper-points", str(POINTS), "--json", "--plot",
                   str(out)])
    assert rc == 0
    assert out.stat().st_size > 10_000
    return json.loads(buf.getvalue())


def test_rows_and_keys(table: dict) -> None:
    keys = {"source", "param", "xi_x_mm_s", "xi_y_mm_s", "drift_mm_s", "omega_deg_s"}
    for part, params in (("tip", (-120, -80, -40, 40, 80, 120)),
                         ("rectilinear", (-1.5e-3, -0.75e-3, 0.0, 0.75e-3, 1.5e-3))):
        rows = table[part]["rows"]
        assert all(set(r) == keys for r in rows)
        for source in ("continuous", "mujoco"):
            got = sorted(r["param"] for r in rows if r["source"] == source)
            assert got == pytest.approx(sorted(params))


def test_paper_points_are_the_shipped_ones(table: dict) -> None:
    names = {"shape_centric_model": "paper: model", "gazebo": "paper: Gazebo",
             "physical_robot": "paper: robot"}
    with POINTS.open(encoding="utf-8") as f:
        want = {(names[r["source"]], float(r["A_bar_mm"])): float(r["xi_omega_deg_per_s"])
                for r in csv.DictReader(f) if abs(float(r["A_bar_mm"])) in (40, 80, 120)}
    got = {(r["source"], r["param"]): r["omega_deg_s"] for r in table["tip"]["rows"]
           if r["source"].startswith("paper")}
    assert got == want


def test_models_are_mirror_symmetric_and_turn_with_the_amplitude(table: dict) -> None:
    rows = table["tip"]["rows"]
    for source in ("continuous", "mujoco"):
        om = {r["param"]: r["omega_deg_s"] for r in rows if r["source"] == source}
        for a in (40.0, 80.0, 120.0):
            assert om[a] > 0.0
            assert om[-a] == pytest.approx(-om[a], rel=0.05)
        assert om[40.0] < om[80.0] < om[120.0]
    rl = table["rectilinear"]["rows"]
    for source in ("continuous", "mujoco"):
        v = {r["param"]: r for r in rl if r["source"] == source}
        assert v[0.0]["xi_x_mm_s"] > 1.0  # it crawls
        assert abs(v[0.0]["omega_deg_s"]) < 0.05 * abs(v[1.5e-3]["omega_deg_s"])
        assert v[-1.5e-3]["omega_deg_s"] == pytest.approx(-v[1.5e-3]["omega_deg_s"], rel=0.1)


def test_unknown_model_is_named(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", "--models", "gazebo"]) == 2
    assert "gazebo" in capsys.readouterr().err
