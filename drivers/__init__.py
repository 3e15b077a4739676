"""I/O adapters.

Built: the CAN servo bus — :mod:`drivers.canbus` (python-can bus factory, candump logging,
python-can-remote server), :mod:`drivers.lockstep_bus` (the synchronous in-process CAN
interface ``lockstep``), :mod:`drivers.cia402` (CiA 402 statusword/controlword),
:mod:`drivers.cia402_master` (the CANopen master, cyclic ``read(t)``/``write(t, …)``),
:mod:`drivers.cia402_config` (what bring-up writes into each drive),
:mod:`drivers.scan` (bus survey) and :mod:`drivers.errors` (the CAN branch of the
exception tree).

Not built yet: Zenoh sessions and key expressions, the MCAP recorder, the clocks (wall and
simulated).
"""
