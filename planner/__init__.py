"""Offboard multi-gait planner (the paper's section IV) and the onboard tracking law.

- :mod:`planner.world` — occupancy maps (ROS map_server YAML + PGM/PNG, parsed) and scenarios.
- :mod:`planner.footprint` — the 800 × 60 mm body, its swept sectors, the collision test.
- :mod:`planner.seed` — pass 1: Dijkstra on a (cell, heading) lattice of crawls and turns.
- :mod:`planner.mpc` — pass 2: the unicycle MPC (casadi + ipopt) within the gaits' limits.
- :mod:`planner.refine` — pass 3: Rectilinear where |ω| allows, Turn-in-Place–Rectilinear–
  Turn-in-Place blocks elsewhere.
- :mod:`planner.pipeline` — the passes end to end, every plan checked before it is returned.
- :mod:`planner.plan` — the plan type and its validating JSON codec (``snakectl.plan/1``).
- :mod:`planner.tracker` — the tracking controller, a pure function of plan, index, pose, time.
- :mod:`planner.kinematic` — the maps as a kinematic motion model.
- :mod:`planner.closed_loop` — the tracker in closed loop with that model, through the real
  gait engine and its command latency.

Pure: uses ``gaits`` for the control-to-action maps; reads no clock, socket or file (a clock
may be injected to time the passes). Errors are :mod:`planner.errors`, under ``SnakectlError``.
"""
