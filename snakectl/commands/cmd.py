"""``snakectl cmd start|pause|resume|stop|estop|reset|deactivate|gait``: one command to the daemon.

``reset`` takes a faulted or e-stopped daemon back to inactive; ``deactivate`` disables the
drives of an active one.

``gait`` is a direct gait command and needs ``--gait tip|rectilinear`` and ``--param X``
(Ā in mm for tip, κ in 1/mm for rectilinear; the daemon checks the limits of its robot).
``--json`` prints the reply (``{"ok", "state", "error"}``).

Exit codes: 0 done, 2 user error, 3 refused by the daemon (or it failed), 4 no answer within
``--timeout`` (or nothing listening at ``--connect``).
"""

from __future__ import annotations

import argparse
import sys

from drivers.messages import COMMANDS  # the wire type's list: one list, not two
from snakectl.commands import _bus


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "cmd", help="send " + ", ".join(COMMANDS) + " to the daemon",
        description="Send one command to the daemon of a robot (a get on snake/NAME/cmd) and "
        "print its answer. Exit codes: 0 done, 2 user error, 3 refused or failed, 4 no "
        "answer in time.")
    p.add_argument("command_name", metavar="COMMAND", choices=COMMANDS,
                   help="one of " + ", ".join(COMMANDS))
    p.add_argument("--gait", choices=("tip", "rectilinear"),
                   help="with COMMAND gait: the gait to run")
    p.add_argument("--param", type=float, metavar="X",
                   help="with COMMAND gait: its parameter (tip: amplitude in mm; "
                   "rectilinear: curvature in 1/mm)")
    _bus.add_bus_options(p, 2.0, "print the daemon's reply as one JSON object")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import msgspec

    from drivers.messages import Command, CommandReply, encode
    from drivers.zenoh_bus import keys

    name = _bus.robot_name(args)
    _bus.check_timeout(args)  # a bad --timeout is refused before anything else
    # raises MessageError (exit 2) for --gait/--param without 'gait', or 'gait' without them
    payload = encode(Command(cmd=args.command_name, gait=args.gait, param=args.param))
    reply, code = _bus.ask(args, name, keys(name).cmd, payload, CommandReply, "command reply")
    if reply is None:
        return code
    if args.json:
        sys.stdout.write(msgspec.json.encode(reply).decode() + "\n")
    elif reply.ok:
        print(f"{args.command_name}: ok, state {reply.state}")
    else:
        print(f"{args.command_name}: refused: {reply.error or 'no reason given'} "
              f"(state {reply.state})")
    return _bus.EXIT_OK if reply.ok else _bus.EXIT_REJECTED
