"""Simulated robot backend.

Built: the shape-centric dynamics (:mod:`sim.body`, :mod:`sim.friction`,
:mod:`sim.dynamics`) with two body sources, the continuous gait curve and the articulated
chain driven by joint angles over time (:mod:`sim.sources`), gait runs and sweeps
(:mod:`sim.runs`) and control-to-action maps (:mod:`sim.maps`). Library modules read no
files and no clocks.

Still to come: the simulated CiA 402 servo drives on the CAN bus, the simulated pose source
and the scenario runner. Uses ``gaits`` and ``drivers``.
"""
