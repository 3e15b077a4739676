"""I/O adapters: the CAN servo bus, the Zenoh bus, the log and the clocks.

- the CAN servo bus — :mod:`drivers.canbus` (python-can bus factory, candump logging,
  python-can-remote server), :mod:`drivers.lockstep_bus` (the synchronous in-process CAN
  interface ``lockstep``), :mod:`drivers.cia402` (CiA 402 statusword/controlword),
  :mod:`drivers.cia402_master` (the CANopen master, cyclic ``read(t)``/``write(t, …)``),
  :mod:`drivers.cia402_master_state` (its states, per-cycle state and events),
  :mod:`drivers.cia402_bringup` (bring-up and recovery: boot-up, SDO configuration, a node
  or the whole bus brought back), :mod:`drivers.cia402_sdo` (one drive's SDO
  configuration), :mod:`drivers.cia402_config` (what bring-up writes into each drive),
  :mod:`drivers.scan` (bus survey) and :mod:`drivers.errors` (the CAN branch of the exception tree);
- the Zenoh bus — :mod:`drivers.zenoh_config` (session configuration, key expressions
  ``snake/<robot>/...``, opening a session, the bus's errors), :mod:`drivers.zenoh_bus`
  (typed publish/subscribe, queryables answered at once or later, requests, liveliness) and
  :mod:`drivers.messages` (the wire types, validated both ways), with
  :mod:`drivers.fleet_messages` (the planning service's and the daemon's description);
- the log — :mod:`drivers.recorder` (the daemon's MCAP log, readable by Foxglove),
  :mod:`drivers.foxglove` (the Foxglove message types it uses, with Foxglove's schemas) and
  :mod:`drivers.foxglove_live` (the same channels live over the Foxglove WebSocket
  protocol);
- :mod:`drivers.clock` — clocks the daemon, the master and the simulated drives share
  (simulated time that moves only when told).
"""
