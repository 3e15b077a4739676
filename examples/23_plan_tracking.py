"""23 — closed loop: the tracker drives a unicycle that moves by the maps, with a bias.

The unicycle stands in for the robot (until the simulator exists): each 0.5 s it moves by the
map's body velocity for the commanded gait and parameter, 8 % slow, with a turn-rate bias of
0.15 deg/s and noise. The tracker (a pure function) closes the loop.
"""

import math

import numpy as np

from planner.kinematic import body_velocity, step_pose
from planner.pipeline import plan_route
from planner.tracker import track
from snakectl.config import load_robot
from snakectl.mapfiles import load_gait_maps, load_scenario

maps = load_gait_maps()
sc, grid = load_scenario("clutter")
plan = plan_route(grid, load_robot(), maps, sc.start, sc.goal, "2026-01-01T00:00:00+00:00").plan
rng = np.random.default_rng(0)
pose, index, t = sc.start, 1, 0.0
while True:
    cmd = track(plan, index, pose, t, maps)
    index = cmd.index
    if cmd.done or t > 2 * plan.duration_s:
        break
    vx, vy, w = body_velocity(maps, cmd.gait, cmd.param)
    pose = step_pose(pose, (0.92 * vx + rng.normal(0, 2), vy + rng.normal(0, 1),
                            w + 0.15 + rng.normal(0, 0.3)), 0.5)
    t += 0.5
miss = math.hypot(pose[0] - sc.goal[0], pose[1] - sc.goal[1])
print(f"reached waypoint {index}/{len(plan.waypoints) - 1} at t = {t:.0f} s "
      f"(plan {plan.duration_s:.0f} s), {miss:.0f} mm from the goal")
