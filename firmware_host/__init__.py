"""Onboard controller daemon. Uses ``gaits``, ``planner`` and ``drivers``, never ``sim``.

- :mod:`firmware_host.assembly` — the one place the daemon is built, from its configuration
  and the handles it is given, with one ordered teardown;
- :mod:`firmware_host.controller` — the control cycle ``read(t) → update(t) → write(t)``
  (tracker, gait engine, smoothing), fed by hand-offs, and the safety rules;
- :mod:`firmware_host.cycle` — the cycle's settings, requests, answers and records;
- :mod:`firmware_host.hardware` — the joints behind one small interface (the CAN master,
  whichever drives answer on the bus);
- :mod:`firmware_host.smoother` — Ruckig jerk-limited smoothing of the 12 joint targets;
- :mod:`firmware_host.lifecycle` — the daemon's states and what each allows;
- :mod:`firmware_host.loop` — running the cycle on the wall clock or a stepped simulated one;
- :mod:`firmware_host.daemon` — the controller on the Zenoh bus (pose subscriber, plan and
  command queryables, status and joints publishers), everything logged to MCAP;
- :mod:`firmware_host.handoff` — hand-offs from the daemon's other threads to its cycle;
- :mod:`firmware_host.plan_intake` — uploaded plans decoded and checked away from the loop;
- :mod:`firmware_host.config` — the daemon's configuration, into a frozen object.
"""
