"""I/O adapters — not built yet.

Will hold: the python-can bus factory and the CANopen (CiA 402) master, Zenoh sessions and
key expressions, the MCAP recorder, and the clocks (wall and simulated).
"""
