"""The whole robot in simulation, step 1: plan a short leg of the corridor scenario and
run it in lockstep — planner → Zenoh → daemon → CAN → simulated drives → body → pose.

The same as ``snakectl scenario corridor --goal 700,1500 --time-limit 60``.
"""

from gaits.table_store import tables_for
from planner.pipeline import plan_route
from planner.plan import encode_plan
from snakectl.config import REPO_ROOT, load_robot
from snakectl.mapfiles import load_gait_maps, load_scenario
from snakectl.scenario import RunSettings, run_lockstep

robot = load_robot()
maps = load_gait_maps()  # regressed from the world the body moves in (MuJoCo, the default)
scenario, grid = load_scenario("corridor")
goal = (700.0, 1500.0)  # 500 mm up the corridor from the scenario's start
plan = plan_route(grid, robot, maps, scenario.start, goal, "2026-12-14T00:00:00+00:00").plan
print(f"plan: {len(plan.waypoints)} waypoints, {plan.duration_s:.0f} s")

tables = tables_for(robot)  # a few seconds, once
result = run_lockstep(robot, grid, plan, encode_plan(plan).encode(), goal, tables, maps,
                      REPO_ROOT / "config" / "snake_servo.eds", RunSettings(time_limit_s=60.0))
s = result.summary()
print(f"reached: {s['reached']}, final error {s['final_error_mm']:.0f} mm, "
      f"{s['collisions']} collisions, min clearance {s['min_clearance_mm']:.0f} mm")
print(f"{s['sim_time_s']:.1f} s simulated in {s['wall_time_s']:.1f} s of wall time "
      f"({s['speedup']}x), ended: {s['end']}")
first, last = result.trajectory[0], result.trajectory[-1]
print(f"body frame from {first.pose[:2]} to ({last.pose[0]:.0f}, {last.pose[1]:.0f}) mm; "
      f"head end at ({last.links_xy_mm[-1][0]:.0f}, {last.links_xy_mm[-1][1]:.0f}) mm")
