"""Simulated robot backend. Uses ``gaits`` and ``drivers``.

Built:

- the shape-centric dynamics (:mod:`sim.body`, :mod:`sim.friction`, :mod:`sim.dynamics`)
  with two body sources, the continuous gait curve and the articulated chain driven by
  joint angles over time (:mod:`sim.sources`), gait runs and sweeps (:mod:`sim.runs`,
  :mod:`sim.batch`) and control-to-action maps (:mod:`sim.maps`);
- the simulated CiA 402 servo drives on the CAN bus — :mod:`sim.cia402` (one drive's
  state machine and servo model, a pure step), :mod:`sim.drive_node` (its object
  dictionary and SDO checks) and :mod:`sim.drives` (the drives on a bus, speaking CANopen,
  with fault injection; the positions they reach are exposed for the dynamics).

Library modules read no files and no clocks. Not built yet: the simulated pose source and
the scenario runner.
"""
