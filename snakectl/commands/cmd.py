"""``snakectl cmd start|pause|resume|stop|estop|reset|deactivate|gait``: one command to the daemon.

``reset`` takes a faulted or e-stopped daemon back to inactive; ``deactivate`` disables the
drives of an active one.

``gait`` is a direct gait command and needs ``--gait tip|rectilinear`` and ``--param X``
(Ā in mm for tip, κ in 1/mm for rectilinear; the daemon checks the limits of its robot).
The daemon runs a direct gait only while its operator is heard from (its
``operator_timeout_s``, 0.5 s by default), as a teleoperation deadman: this command keeps
sending it every ``--keepalive`` seconds (0.1) until Ctrl-C or ``--duration S``, then
sends ``stop``. ``--once`` sends it once (the robot then stops within the timeout).
``--json`` prints the reply (``{"schema", "ok", "state", "error", "reasons"}``).

``start`` is answered once every drive reports operation enabled (or with the nodes that
did not), so its reply may take a moment: the default ``--timeout`` is 5 s.

Exit codes: 0 done, 2 user error, 3 refused by the daemon (or it failed), 4 no answer within
``--timeout`` (or nothing listening at ``--connect``).
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from drivers.messages import COMMANDS  # the wire type's list: one list, not two
from gaits.names import GAITS
from snakectl.commands import _bus

if TYPE_CHECKING:
    from drivers.messages import CommandReply


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "cmd", help="send " + ", ".join(COMMANDS) + " to the daemon",
        description="Send one command to the daemon of a robot (a get on snake/NAME/cmd) and "
        "print its answer. Exit codes: 0 done, 2 user error, 3 refused or failed, 4 no "
        "answer in time.")
    p.add_argument("command_name", metavar="COMMAND", choices=COMMANDS,
                   help="one of " + ", ".join(COMMANDS))
    p.add_argument("--gait", choices=[str(g) for g in GAITS],
                   help="with COMMAND gait: the gait to run")
    p.add_argument("--param", type=float, metavar="X",
                   help="with COMMAND gait: its parameter (tip: amplitude in mm; "
                   "rectilinear: curvature in 1/mm)")
    p.add_argument("--duration", type=float, metavar="S",
                   help="with COMMAND gait: keep the gait alive S seconds, then stop "
                   "(default: until Ctrl-C)")
    p.add_argument("--keepalive", type=float, default=0.1, metavar="S",
                   help="with COMMAND gait: seconds between repeats (default 0.1; must be "
                   "below the daemon's operator_timeout_s)")
    p.add_argument("--once", action="store_true",
                   help="with COMMAND gait: send it once and return (the daemon stops the "
                   "gait when it hears nothing more within its operator timeout)")
    _bus.add_bus_options(p, 5.0, "print the daemon's reply as one JSON object")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from drivers.messages import Command, CommandReply, encode
    from drivers.zenoh_config import keys

    name = _bus.robot_name(args)
    _bus.check_timeout(args)  # a bad --timeout is refused before anything else
    # raises MessageError (exit 2) for --gait/--param without 'gait', or 'gait' without them
    payload = encode(Command(cmd=args.command_name, gait=args.gait, param=args.param))
    if args.command_name == "gait" and not args.once:
        return _keep_alive(args, name, payload)
    reply, code = _bus.ask(args, name, keys(name).cmd, payload, CommandReply, "command reply")
    if reply is None:
        return code
    return _print(args, reply)


def _print(args: argparse.Namespace, reply: CommandReply) -> int:
    import msgspec

    if args.json:
        sys.stdout.write(msgspec.json.encode(reply).decode() + "\n")
    elif reply.ok:
        print(f"{args.command_name}: ok, state {reply.state}")
    else:
        print(f"{args.command_name}: refused: {reply.error or 'no reason given'} "
              f"(state {reply.state})")
    return _bus.EXIT_OK if reply.ok else _bus.EXIT_REJECTED


def _keep_alive(args: argparse.Namespace, name: str, payload: bytes) -> int:
    """Repeat the gait command until Ctrl-C / SIGTERM or ``--duration``, then stop."""
    import signal
    import time

    from drivers.messages import Command, CommandReply, encode
    from drivers.zenoh_config import keys
    from gaits.errors import check_range

    every = check_range("--keepalive", args.keepalive, 0.01, 10.0, "s")
    if args.duration is not None:
        check_range("--duration", args.duration, 0.0, 1e7, "s")
    session = _bus.open_client(args, name)
    if session is None:
        return _bus.EXIT_TIMEOUT
    key = keys(name).cmd
    stop = {"now": False}

    def on_signal(*_: object) -> None:
        stop["now"] = True

    old = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        reply, code = _bus.ask(args, name, key, payload, CommandReply, "command reply", session)
        if reply is None:
            return code
        rc = _print(args, reply)
        if rc != _bus.EXIT_OK:
            return rc
        if not args.json:
            print(f"gait: keeping it alive every {every:g} s "
                  + (f"for {args.duration:g} s" if args.duration is not None
                     else "until Ctrl-C"), flush=True)
        t0 = time.monotonic()
        while not stop["now"] and (args.duration is None
                                   or time.monotonic() - t0 < args.duration):
            time.sleep(every)
            reply, code = _bus.ask(args, name, key, payload, CommandReply, "command reply",
                                   session)
            if reply is None or not reply.ok:
                if reply is not None:
                    _print(args, reply)
                return code if reply is None else _bus.EXIT_REJECTED
        reply, code = _bus.ask(args, name, key, encode(Command(cmd="stop")), CommandReply,
                               "command reply", session)
        if reply is not None and not args.json:
            print(f"stop: {'ok' if reply.ok else 'refused: ' + str(reply.error)}, "
                  f"state {reply.state}")
        return _bus.EXIT_OK if reply is not None and reply.ok else code
    finally:
        for sig, handler in old.items():
            signal.signal(sig, handler)
        session.close()
