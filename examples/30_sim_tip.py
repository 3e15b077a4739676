"""Turn-in-Place on the shape-centric dynamics: 3 cycles at Ā = 100 mm, both body models.

The continuous model is the gait's body curve with the paper's contact schedule; the
articulated model is the 13-link chain driven by the fitted joint angles.
"""

from sim.runs import run_gait
from snakectl.config import load_robot

robot = load_robot()
for model in ("continuous", "articulated"):
    r = run_gait("tip", 100.0, robot, model, cycles=3)
    dx, dy, dth = r.net
    print(f"{model:12s} 3 cycles: turned {dth:6.2f}°, moved ({dx:5.1f}, {dy:5.1f}) mm; "
          f"mean ω = {r.xi_mean[2]:.3f} deg/s")
