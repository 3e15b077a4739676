"""Simulated robot backend — not built yet.

Will hold: the shape-centric dynamics (continuous and articulated bodies), the simulated
CiA 402 servo drives on the CAN bus, the simulated pose source and the scenario runner.
Uses ``gaits`` and ``drivers``.
"""
