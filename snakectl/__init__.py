"""snakectl — the command line and configuration edge of the snake robot project.

This package is the front door: it parses arguments, loads configuration files (command
line, then environment, then the default file — in that order: :mod:`snakectl.config`,
:mod:`snakectl.mapfiles`) and hands typed, frozen objects to the library packages
(``gaits``, ``planner``, ``drivers``, ``sim``, ``firmware_host``), which never open a file
themselves. :mod:`snakectl.cli` has one sub-command per job (``snakectl/commands/``);
:mod:`snakectl.scenario` and :mod:`snakectl.scenario_processes` run a scenario — plan,
upload over Zenoh, the daemon tracking against the simulated robot — in one process on a
simulated clock (through the lockstep harness :mod:`snakectl.lockstep`, which steps the
daemon's and the simulated robot's assemblies together) or in several on the wall clock;
:mod:`snakectl.planner_service` is the planning service on the bus (its workers run
:mod:`snakectl.planner_jobs`); :mod:`snakectl.security` makes the secure profile of one
robot and :mod:`snakectl.fleet_security` that of a fleet under a router; ``snakectl/plots/`` and
:mod:`snakectl.plan_plot` draw the pictures.
"""

__version__ = "0.1.0"
