"""Rectilinear on the dynamics: the wave runs to the head (f = −0.4 Hz) and the body
crawls forward; a positive reference curvature turns it to the left."""

from sim.runs import run_gait
from snakectl.config import load_robot

robot = load_robot()
for kappa in (0.0, 1e-3):
    r = run_gait("rectilinear", kappa, robot, "continuous", cycles=2)
    v = r.xi_mean
    print(f"κ = {kappa:g} 1/mm: forward {v[0]:.1f} mm/s, lateral {v[1]:.2f} mm/s, "
          f"turning {v[2]:.3f} deg/s")
