"""The articulated body from joint angles over time — what the simulated robot backend will
feed it from the positions the drives reach. Here: one lateral bend that opens and closes
while the tail and head links alternately lift (a hand-made, non-gait motion)."""

import math

import numpy as np

from sim.dynamics import Model, simulate
from sim.sources import ChainSource, Periodic
from snakectl.config import load_robot

robot = load_robot()
period = 4.0


def joints(t: float) -> np.ndarray:
    q = np.zeros(12)
    phase = 2 * math.pi * t / period
    q[robot.is_yaw] = 0.4 * math.sin(phase)  # every yaw joint bends the same way
    q[1] = 0.3 * max(0.0, math.sin(phase))  # first pitch joint: lifts the tail link
    q[11] = -0.3 * max(0.0, -math.sin(phase))  # last pitch joint: lifts the head link
    return q


source = Periodic(ChainSource(joints, robot), period, 200)
traj = simulate(source, Model(), 3 * period, period / 200)
x, y, th = traj.pose[-1]
print(f"3 cycles of hand-made joint motion: ({x:.1f}, {y:.1f}) mm, {math.degrees(th):.2f}°")
