"""Onboard controller daemon — not built yet.

Will hold: the real-time read → update → write loop, its lifecycle and safety checks, Ruckig
smoothing of the 12 joint targets, the Zenoh plan and command queryables, and the MCAP log.
Uses ``gaits``, ``planner`` and ``drivers``, never ``sim``.
"""
