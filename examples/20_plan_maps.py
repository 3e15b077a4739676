"""20 — control-to-action maps: build one from points, evaluate it, invert it.

The provisional map set ``maps/paper_gazebo.json`` is the paper's Gazebo data; here a Φ^TiP
is fitted from a few points and inverted, as the planner and the tracker do.
"""

import numpy as np

from gaits.maps import ControlToActionMap
from snakectl.mapfiles import load_gait_maps

a = np.array([-120.0, -60.0, 0.0, 60.0, 120.0])
xi = np.stack([np.full(5, 5.3), np.zeros(5), 0.0382 * a], axis=1)  # x mm/s, y mm/s, ω deg/s
tip = ControlToActionMap.from_points("tip", a, xi, model="example: linear form",
                                     degrees={"x": 0})
print("Φ^TiP(80 mm)      =", [round(float(v), 3) for v in tip.evaluate(80.0)])
print("ω range (deg/s)   =", [round(v, 3) for v in tip.omega_range()])
print("Ā for 2 deg/s     =", round(tip.inverse_omega(2.0), 2), "mm")
print("Ā for 9 deg/s     =", tip.inverse_omega(9.0), "mm (saturated)")

maps = load_gait_maps()
print("paper Φ^RL(1e-3)  =", [round(float(v), 4) for v in maps.rectilinear.evaluate(1e-3)])
print("model:", maps.tip.model)
