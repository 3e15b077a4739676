"""``snakectl router``: the site's Zenoh router, which every daemon, pose source, planner and
tool of a fleet connects to.

A zenoh session in router mode, configured by ``config/zenoh/router.json5`` (loopback,
``tcp/127.0.0.1:7447``, multicast scouting off) or ``--config FILE``; ``--listen`` replaces
the file's endpoints. It routes publications, queries and liveliness tokens between its
clients until SIGTERM or Ctrl-C. It prints one line on stdout once it listens::

    snakectl router: listening on tcp/127.0.0.1:7447 (config config/zenoh/router.json5)

Exit codes: 0 stopped by a signal, 2 user error (a bad file or endpoint), 3 the session
could not open (a port in use).
"""

from __future__ import annotations

import argparse
import sys

from snakectl.commands import _bus

#: the router's configuration file unless --config is given
DEFAULT_ROUTER_FILE = "config/zenoh/router.json5"


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "router", help="run the site's Zenoh router (every daemon and tool connects to it)",
        description="A zenoh session in router mode that routes publications, queries and "
        "liveliness between the fleet's daemons, pose sources and tools, until SIGTERM or "
        "Ctrl-C. Exit codes: 0 stopped by a signal, 2 user error, 3 the session could not "
        "open.")
    p.add_argument("--config", metavar="FILE", default=None,
                   help=f"zenoh configuration file of the router (JSON5, mode 'router'; "
                   f"default: {DEFAULT_ROUTER_FILE} of the checkout: loopback, "
                   "tcp/127.0.0.1:7447, multicast scouting off)")
    p.add_argument("--listen", metavar="ENDPOINT", action="append", default=None,
                   help="an endpoint to listen on instead of the file's (repeatable), e.g. "
                   "tcp/127.0.0.1:7447")
    p.add_argument("--duration", metavar="S", type=float, default=None,
                   help="stop after S seconds (default: run until a signal)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import signal
    import threading
    from pathlib import Path

    from drivers.zenoh_config import ZenohError, open_router, router_config
    from gaits.errors import check_range
    from snakectl.config import REPO_ROOT

    duration = (None if args.duration is None
                else check_range("--duration", args.duration, 0.0, 1e9, "s"))
    path = Path(args.config) if args.config else REPO_ROOT / DEFAULT_ROUTER_FILE
    cfg = router_config(path, tuple(args.listen or ()))
    stop = threading.Event()

    def on_signal(signum: int, _frame: object) -> None:
        stop.set()

    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, on_signal)
    try:
        session = open_router(cfg)
    except ZenohError as exc:
        _bus.fail(args, str(exc))
        return _bus.EXIT_REJECTED
    try:
        print(f"snakectl router: listening on {', '.join(cfg.listen)} (config {path})",
              flush=True)
        stop.wait(duration)
    finally:
        session.close()
    print("snakectl router: stopped", file=sys.stderr, flush=True)
    return _bus.EXIT_OK
