"""21 — plan a scenario: seed path, unicycle MPC, multi-gait refinement, and the picture.

Same as ``snakectl plan --scenario corridor --plot out/21_plan_corridor.png``.
"""

import time
from pathlib import Path

from planner.pipeline import plan_route
from snakectl.config import load_robot
from snakectl.mapfiles import load_gait_maps, load_scenario
from snakectl.plan_plot import draw_plan

sc, grid = load_scenario("corridor")
result = plan_route(grid, load_robot(), load_gait_maps(), sc.start, sc.goal,
                    created="2026-01-01T00:00:00+00:00", clock=time.perf_counter)
p = result.plan
print(f"{sc.name}: {len(p.waypoints)} waypoints, {p.length_mm / 1000:.1f} m, "
      f"{p.duration_s:.0f} s, {p.gait_switches} gait switches, method {result.method}")
print("pass times (s):", {k: round(v, 3) for k, v in result.pass_times_s.items()})
Path("out").mkdir(exist_ok=True)
draw_plan(grid, result, sc.start, sc.goal, "out/21_plan_corridor.png")
print("picture: out/21_plan_corridor.png")
