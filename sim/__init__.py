"""Simulated robot backend. Uses ``gaits`` and ``drivers``.

Built: the simulated CiA 402 servo drives on the CAN bus — :mod:`sim.cia402` (one drive's
state machine and servo model, a pure step), :mod:`sim.drive_node` (its object dictionary
and SDO checks) and :mod:`sim.drives` (the drives on a bus, speaking CANopen, with fault
injection; the positions they reach are exposed for the dynamics).

Not built yet: the shape-centric dynamics (continuous and articulated bodies), the
simulated pose source and the scenario runner.
"""
