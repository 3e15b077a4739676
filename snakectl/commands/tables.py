"""``snakectl tables build``: the gaits' joint tables built ahead of time into a cache folder.

The daemon (``snakectl run``) loads its joint tables from the folder its configuration's
``[daemon] table_cache`` names, and builds and stores any that is missing or does not match
(:mod:`gaits.table_store`: a file is keyed by a hash of the robot description, the gait, the
grid and the fitting code). Building takes a few seconds a gait on a desktop CPU and far
longer on a small or loaded one, so an install step runs this once, as the user the daemon
runs as, into the same folder:

    sudo -u snakectl snakectl --robot /etc/snakectl/robot.toml tables build \\
        --config /etc/snakectl/daemon.toml

``--cache DIR`` names the folder itself (in place of ``--config``); ``--gait NAME`` (again
for more) builds those gaits (default: the ones the daemon uses, the mapped gaits; ``all``:
every gait). A table already there and matching is loaded and checked, not rebuilt.
Progress goes to stderr; ``--json`` prints one object on stdout:
``{"cache": DIR, "tables": [{"gait", "file", "status", "seconds"}]}``, status one of
``loaded``, ``built``, ``rebuilt`` (a file that did not match: warned on stderr).
Exit code 0, or 2 for a bad argument or a folder that cannot be written.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from gaits.names import GAITS, MAPPED_GAITS


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("tables", help="the gaits' joint tables built ahead of time into the "
                       "daemon's cache folder", description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    verbs = p.add_subparsers(dest="verb", metavar="VERB", required=True)
    b = verbs.add_parser("build", help="build (or check) the tables in a cache folder",
                         description=__doc__,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    where = b.add_mutually_exclusive_group(required=True)
    where.add_argument("--cache", metavar="DIR", help="the cache folder")
    where.add_argument("--config", metavar="FILE.toml",
                       help="the daemon configuration whose [daemon] table_cache is the folder")
    b.add_argument("--gait", action="append", metavar="NAME",
                   choices=[*GAITS, "all"],
                   help="a gait to build (repeat for more; 'all': every gait; default: "
                   + ", ".join(MAPPED_GAITS) + ")")
    b.add_argument("--json", action="store_true", help="print one JSON summary on stdout")
    b.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import time

    from gaits.errors import ConfigError
    from gaits.registry import get_gait
    from gaits.table_store import cached_table, table_key, table_path
    from snakectl.commands.run import load_daemon_config
    from snakectl.config import load_robot

    if args.cache is not None:
        if not args.cache:
            raise ConfigError("--cache", args.cache, "must name a folder")
        cache = Path(args.cache)
    else:
        found = load_daemon_config(Path(args.config)).table_cache
        if found is None:
            raise ConfigError(f"{args.config}: daemon.table_cache", "",
                              "is not set: the daemon keeps no tables (give --cache DIR)")
        cache = found
    robot = load_robot(args.robot)
    names = args.gait or list(MAPPED_GAITS)
    gaits = list(GAITS) if "all" in names else list(dict.fromkeys(names))
    try:
        cache.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError("cache folder", str(cache),
                          f"cannot be made ({exc.strerror or exc})") from None
    rows = []
    for g in gaits:
        spec = get_gait(g)
        path = table_path(cache, spec.name, table_key(spec, robot, None, 100))
        print(f"snakectl tables: {g}: ...", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        _, status = cached_table(spec, robot, cache)
        seconds = time.perf_counter() - t0
        if not path.is_file():
            raise ConfigError("cache folder", str(cache), f"{path.name} could not be written")
        print(f"snakectl tables: {g}: {status} in {seconds:.1f} s: {path}", file=sys.stderr,
              flush=True)
        rows.append({"gait": str(g), "file": str(path), "status": status,
                     "seconds": round(seconds, 3)})
    if args.json:
        print(json.dumps({"cache": str(cache), "tables": rows}))
    return 0
