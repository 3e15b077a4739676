"""Offboard multi-gait planner (the paper's section IV) — not built yet.

Will hold: the plan type and its JSON codec, occupancy maps, pass 1 (seed path), pass 2
(unicycle MPC within the gaits' limits), pass 3 (multi-gait refinement with
Turn-in-Place/Rectilinear/Turn-in-Place inserts) and the tracking controller. Pure: uses
``gaits`` for the control-to-action maps, reads no clock, socket or file.
"""
