"""``snakectl plan``: the flags and unit-suffixed JSON keys of the issue, files written, and
user errors ending with exit code 2 and a one-line message."""

from __future__ import annotations

import json

import pytest

from planner.plan import decode_plan
from snakectl.cli import main


def test_plan_scenario_json_out_plot(tmp_path, capsys):
    out, png = tmp_path / "plan.json", tmp_path / "plan.png"
    assert main(["plan", "--scenario", "clutter", "--json", "--out", str(out),
                 "--plot", str(png)]) == 0
    doc = json.loads(capsys.readouterr().out)
    s = doc["summary"]
    for key in ("length_mm", "duration_s", "gait_switches", "planning_time_s", "pass_times_s"):
        assert key in s
    assert set(s["pass_times_s"]) >= {"seed_s", "mpc_s", "refine_s"}
    plan = decode_plan(out.read_text())
    assert plan.to_mapping() == doc["plan"]
    assert set(doc["plan"]["waypoints"][0]) == {"t_s", "x_mm", "y_mm", "theta_deg", "gait",
                                                 "param"}
    assert png.stat().st_size > 10_000


def test_plan_map_start_goal_text(capsys):
    assert main(["plan", "--map", "scenarios/clutter.yaml", "--start", "800,800,0",
                 "--goal", "4000,800"]) == 0
    text = capsys.readouterr().out
    assert "gait switches" in text and "planned in" in text


def test_user_errors_exit_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text("image: x.pgm\n")
    assert main(["plan", "--map", str(bad), "--start", "0,0,0", "--goal", "1,1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("snakectl plan: error:") and "resolution" in err
    assert main(["plan", "--scenario", "clutter", "--goal", "2200,1700"]) == 2
    assert "goal" in capsys.readouterr().err
    assert main(["plan", "--scenario", "nowhere"]) == 2
    assert "no such scenario" in capsys.readouterr().err


def test_the_default_maps_follow_the_world_and_time_the_plan(tmp_path, capsys):
    """Without --maps the plan is timed by the maps of its world: the same route planned
    with --maps naming them is the same plan; the two worlds' maps give different plans."""
    from snakectl.mapfiles import WORLD_MAP_FILES

    plans = {}
    for world in ("articulated", "mujoco"):
        for explicit in (False, True):
            out = tmp_path / f"{world}{explicit}.json"
            argv = ["plan", "--scenario", "corridor", "--goal", "700,1800", "--out", str(out)]
            argv += ["--maps", str(WORLD_MAP_FILES[world])] if explicit else ["--world", world]
            assert main(argv) == 0
            plans[world, explicit] = decode_plan(out.read_text()).waypoints
    capsys.readouterr()
    for world in ("articulated", "mujoco"):
        assert [w.t_s for w in plans[world, False]] == [w.t_s for w in plans[world, True]]
    assert [w.t_s for w in plans["articulated", False]] != [w.t_s for w in plans["mujoco", False]]


def test_plan_with_a_turning_gait_names_only_it_and_rectilinear(tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["plan", "--scenario", "alcove", "--turning-gait", "cmu-turn", "--json",
                 "--out", str(out)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["summary"]["turn_gaits"] == ["cmu-turn"] and doc["summary"]["tip_spots"] == 0
    assert {w.gait for w in decode_plan(out.read_text()).waypoints} == {"rectilinear",
                                                                        "cmu-turn"}
    # the Omega Turn drifts metres as it turns: no collision-free turn round in the alcove
    assert main(["plan", "--scenario", "alcove", "--turning-gait", "omega"]) == 2
    assert "no collision-free plan" in capsys.readouterr().err


@pytest.mark.e2e  # a scenario run in the MuJoCo world (2 s simulated; the tables: seconds)
def test_scenario_runs_a_given_plan_file_from_its_first_waypoint(tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["plan", "--scenario", "alcove", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["scenario", "alcove", "--plan", str(out), "--time-limit", "2",
                 "--json"]) == 1  # 2 s in the MuJoCo world: not there yet
    doc = json.loads(capsys.readouterr().out)
    first = decode_plan(out.read_text()).waypoints[0]
    assert doc["trajectory"][0]["pose"][:2] == [first.x_mm, first.y_mm]
    assert doc["sim_time_s"] <= 2.0 + 1e-9
    assert main(["scenario", "--plan", str(out)]) == 2
    assert "needs a scenario NAME" in capsys.readouterr().err
