"""The alcove scenario whole in the MuJoCo world, as ``snakectl scenario alcove --json
--turning-gait G`` runs it, for the turning gaits the planner finds a plan with
(Turn-in-Place and CMU's turn-in-place; docs/turning.md has every gait's run): each turns
round inside the alcove and ends within 150 mm of the goal in the room with no link
touching a wall (the independent rectangle checker of tests/support/plan_checks.py). Two
to three minutes each, at once in their own processes. Marked ``e2e``."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

from snakectl.mapfiles import load_scenario
from tests.support.plan_checks import chain_collisions

pytestmark = pytest.mark.e2e
GAITS = ("tip", "cmu-turn")
WAIT_S = 3600.0
ALCOVE_X_MM = (4700.0, 6200.0)


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    out = tmp_path_factory.mktemp("alcove")
    env = dict(os.environ, MPLBACKEND="Agg")
    procs = {}
    for gait in GAITS:
        f = open(out / f"{gait}.json", "w", encoding="utf-8")  # closed below
        procs[gait] = (subprocess.Popen(
            [sys.executable, "-m", "snakectl", "scenario", "alcove", "--world", "mujoco",
             "--turning-gait", gait, "--json", "--plan-out", str(out / f"{gait}.plan.json")],
            stdout=f, stderr=subprocess.PIPE, text=True, env=env), f)
    docs = {}
    for gait, (p, f) in procs.items():
        try:
            _, err = p.communicate(timeout=WAIT_S)
        finally:
            p.kill()
            f.close()
        assert p.returncode in (0, 1), f"{gait}: exit {p.returncode}\n{err[-3000:]}"
        docs[gait] = (json.loads((out / f"{gait}.json").read_text(encoding="utf-8")),
                      json.loads((out / f"{gait}.plan.json").read_text(encoding="utf-8")))
    return docs


@pytest.mark.parametrize("gait", GAITS)
def test_alcove_turned_round_in_and_left_with_the_gait(robot, results, gait):
    doc, plan = results[gait]
    sc, grid = load_scenario("alcove")
    assert {w["gait"] for w in plan["waypoints"][1:]} == {"rectilinear", gait}
    last = doc["trajectory"][-1]["pose"]
    error = math.hypot(last[0] - sc.goal[0], last[1] - sc.goal[1])
    assert doc["reached"] and error <= 150.0, f"{gait}: {error:.0f} mm from the goal"
    bad = chain_collisions(robot, grid, ((s["t_s"], s["links_xy_mm"])
                                         for s in doc["trajectory"]))
    assert bad == [], f"{gait}: {len(bad)} link collisions, first {bad[:3]}"
    assert doc["collisions"] == 0 and doc["min_clearance_mm"] > 0
    # the body came round (heading within 30° of the way out) while inside the alcove
    turned = [s["pose"] for s in doc["trajectory"]
              if abs((s["pose"][2] - 180.0 + 180.0) % 360.0 - 180.0) < 30.0]
    assert turned and ALCOVE_X_MM[0] < turned[0][0] < ALCOVE_X_MM[1]
