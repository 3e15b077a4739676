"""`snakectl gait` and `snakectl sim` for the turning gaits: each runs, the fit is exact and
within the timing's share of the limits; the continuous model is refused by name; in the
MuJoCo world CMU's turn-in-place turns, and its mirror image turns back."""

from __future__ import annotations

import json

import pytest

from gaits.timing import LIMIT_FRACTION
from snakectl.cli import main

NEW = ("omega", "cmu-turn", "conical-sidewinding", "frequency-turning")


@pytest.mark.parametrize("gait", NEW)
def test_gait_command_runs_each(gait, capsys):
    assert main(["gait", str(gait), "--amplitude", "-0.3", "--rate", "5", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["gait"] == gait and out["amplitude_rad"] == -0.3
    assert out["summary"]["fit_error_max_mm"] < 1e-6
    assert out["summary"]["saturated_samples"] == 0
    assert out["timing"]["velocity_ratio"] <= LIMIT_FRACTION + 1e-9


def test_gait_command_refuses_past_the_limit(capsys):
    assert main(["gait", "cmu-turn", "--amplitude", "1.2"]) == 2
    assert "amplitude_rad" in capsys.readouterr().err


def test_sim_refuses_the_continuous_model_by_name(capsys):
    assert main(["sim", "omega", "--amplitude", "0.2"]) == 2
    assert "--model articulated or mujoco" in capsys.readouterr().err


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_sim_cmu_turn_in_mujoco_turns_with_the_sign_of_a(sign, capsys):
    """Positive a turns counter-clockwise (as Turn-in-Place's positive Ā); the mirror image
    the other way, by the world's left-right symmetry."""
    assert main(["sim", "cmu-turn", "--amplitude", str(0.5 * sign), "--model", "mujoco",
                 "--cycles", "2", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["model"] == "mujoco" and out["cycles"] == 2
    turn = out["dtheta_deg"] * sign
    assert turn > 30.0  # two cycles: well over a degree a cycle
    assert abs(out["xi_mean"][2]) == pytest.approx(turn / out["duration_s"], rel=0.05)


@pytest.mark.parametrize("gait", ["omega", "cmu-turn", "conical-sidewinding",
                                  "frequency-turning"])
def test_sweep_grid_of_each_turning_gait_spans_its_limits_in_eighths(gait):
    import numpy as np

    from gaits.registry import get_gait
    from sim.runs import default_values

    lim = get_gait(gait).limit
    np.testing.assert_allclose(default_values(gait), lim * np.arange(-8, 9) / 8, atol=1e-12)


def test_sweep_of_a_turning_gait_refuses_the_continuous_model(capsys):
    assert main(["sweep", "omega", "--model", "continuous", "--jobs", "1"]) == 2
    assert "no continuous body curve" in capsys.readouterr().err
