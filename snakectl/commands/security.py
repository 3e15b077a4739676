"""``snakectl security init DIR``: the secure Zenoh profile in one command.

Writes a certificate authority, a certificate and key for each role (daemon, planner,
operator, pose source, monitor) and each role's Zenoh configuration (mutual TLS, access
control by certificate common name; :mod:`snakectl.security` says what each role may do).
Then: the daemon runs with ``[bus] zenoh_config = "DIR/daemon.json5"`` (the robot's
``config/daemon.toml`` points at ``/etc/snakectl/security/daemon.json5``), and every client
tool with ``--zenoh-config DIR/<role>.json5`` (or ``SNAKECTL_ZENOH_CONFIG``).

``--fleet --robots alpha,beta``: the set-up of a fleet under one router instead
(:mod:`snakectl.fleet_security`): the router runs with ``snakectl router --config
DIR/router.json5``, which holds every rule; each robot's daemon with ``DIR/daemon-<robot>.json5``,
its pose source with ``DIR/pose-<robot>.json5``, and the planner, operator and monitor with
``DIR/<role>.json5``.
"""

from __future__ import annotations

import argparse
import json


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("security", help="the secure Zenoh profile: certificates and rules",
                       description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    what = p.add_subparsers(dest="security_command", metavar="SUBCOMMAND", required=True)
    i = what.add_parser(
        "init", help="make a CA, the role certificates and their zenoh configurations",
        description="Make DIR (0700) with ca/ca.pem and ca/ca.key, ROLE/cert.pem and "
        "ROLE/key.pem (0600) and ROLE.json5 for the roles daemon, planner, operator, pose, "
        "monitor. Move DIR/ca/ca.key off the robot once the certificates are made; copy to "
        "each machine only its role's files and ca/ca.pem. With --fleet --robots A,B: the "
        "set-up of a fleet under one router instead (router.json5 holds the rules; "
        "daemon-A.json5, pose-A.json5 per robot; planner, operator, monitor).")
    i.add_argument("directory", metavar="DIR", help="where to write (made if missing)")
    i.add_argument("--robot-name", "--robot", dest="robot_name", metavar="NAME",
                   help="robot whose keys snake/NAME/... the rules name (default: the name in "
                   "the robot description)")
    i.add_argument("--endpoint", metavar="ENDPOINT", default=None,
                   help="where the daemon listens (with --fleet: the router; default "
                   "tls/127.0.0.1:7447)")
    i.add_argument("--connect", metavar="ENDPOINT",
                   help="where the other roles connect (default: --endpoint); its host is "
                   "named in the daemon's (with --fleet: the router's) certificate")
    i.add_argument("--host", metavar="NAME", action="append", default=[],
                   help="another host name or IP address clients may reach the daemon (with "
                   "--fleet: the router) at "
                   "(repeatable; localhost and 127.0.0.1 are always named)")
    i.add_argument("--days", type=int, default=825, metavar="N",
                   help="validity of the role certificates (default 825 days; the CA: at "
                   "least 10 years)")
    i.add_argument("--daemon-group", metavar="GROUP",
                   help="the group of the daemon's service (snakectl): the daemon's key and "
                   "configuration become readable by it, nothing else does")
    i.add_argument("--force", action="store_true",
                   help="replace a set-up already in DIR (every certificate is made anew)")
    i.add_argument("--fleet", action="store_true",
                   help="the set-up of a fleet under one router (snakectl router --config "
                   "DIR/router.json5 holds the rules): a certificate per robot's daemon and "
                   "pose source, the planner, operator, monitor and router; needs --robots")
    i.add_argument("--robots", metavar="A,B,...",
                   help="with --fleet: the robots' names, comma-separated")
    i.add_argument("--json", action="store_true", help="print what was written as JSON")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from snakectl.commands._bus import robot_name
    from snakectl.security import DEFAULT_TLS_ENDPOINT, ROLES, common_name, init_security

    if args.fleet or args.robots is not None:
        return run_fleet(args)
    name = robot_name(args)
    setup = init_security(Path(args.directory), robot=name,
                          endpoint=args.endpoint or DEFAULT_TLS_ENDPOINT, connect=args.connect,
                          hosts=args.host, days=args.days, force=args.force,
                          daemon_group=args.daemon_group)
    if args.json:
        print(json.dumps({"robot": name, **setup.to_mapping()}))
        return 0
    d = setup.directory
    print(f"secure profile for robot {name} in {d}")
    print(f"  CA      {setup.ca_cert}  (its key {setup.ca_key}: keep it off the robot)")
    for role in ROLES:
        print(f"  {role:<8} {setup.configs[role]}  (certificate CN {common_name(role)}: "
              f"{ROLES[role]})")
    print("next:")
    print(f"  daemon:   [bus] zenoh_config = \"{setup.configs['daemon']}\" in its TOML, or "
          f"snakectl run --config FILE --zenoh-config {setup.configs['daemon']}")
    print(f"  operator: snakectl cmd start --zenoh-config {setup.configs['operator']}")
    print(f"  planner:  snakectl upload PLAN.json --zenoh-config {setup.configs['planner']}")
    print(f"  monitor:  snakectl status --follow --zenoh-config {setup.configs['monitor']}")
    print(f"  pose:     snakectl sim robot ... --zenoh-config {setup.configs['pose']}")
    return 0


def run_fleet(args: argparse.Namespace) -> int:
    """``--fleet``: the router's configuration and every identity's."""
    from pathlib import Path

    from gaits.errors import ConfigError
    from snakectl.fleet_security import FLEET_ROLES, init_fleet_security
    from snakectl.security import DEFAULT_TLS_ENDPOINT

    if not args.fleet:
        raise ConfigError("--robots", args.robots, "is for a fleet: give --fleet too")
    if args.robots is None:
        raise ConfigError("--fleet", True, "name the robots: --robots alpha,beta")
    for option in ("robot_name", "daemon_group"):
        if getattr(args, option) is not None:
            flag = "--" + option.replace("_", "-")
            raise ConfigError(flag, getattr(args, option), "is for one robot, not with --fleet "
                              "(name the robots with --robots)")
    robots = [r.strip() for r in args.robots.split(",")]
    setup = init_fleet_security(Path(args.directory), robots=robots,
                                endpoint=args.endpoint or DEFAULT_TLS_ENDPOINT,
                                connect=args.connect, hosts=args.host, days=args.days,
                                force=args.force)
    if args.json:
        print(json.dumps(setup.to_mapping()))
        return 0
    c = setup.configs
    print(f"secure profile of a fleet ({', '.join(setup.robots)}) in {setup.directory}")
    print(f"  CA            {setup.ca_cert}  (its key {setup.ca_key}: keep it offline)")
    print(f"  router        {c['router']}  (holds every rule)")
    for i in setup.identities:
        print(f"  {i.name:<13} {c[i.name]}  (CN {i.common_name}: {FLEET_ROLES[i.role]})")
    first = setup.robots[0]
    print("next:")
    print(f"  router:   snakectl router --config {c['router']}")
    print(f"  daemon:   [bus] zenoh_config = \"{c['daemon-' + first]}\" in robot {first}'s "
          "TOML (each robot its own)")
    print(f"  pose:     snakectl sim robot ... --zenoh-config {c['pose-' + first]}")
    print(f"  planner:  snakectl planner serve --zenoh-config {c['planner']}")
    print(f"  operator: snakectl cmd start --robot {first} --zenoh-config {c['operator']}")
    print(f"  monitor:  snakectl status --all --zenoh-config {c['monitor']}")
    return 0
