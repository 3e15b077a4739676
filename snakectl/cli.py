"""The ``snakectl`` command: one sub-command per job, each in ``snakectl/commands/``.

Sub-commands are registered by name in :data:`SUBCOMMANDS`; each module has
``register(subparsers)`` and keeps heavy imports inside its run function, so ``--help``
stays fast. Every :class:`~gaits.errors.SnakectlError` ends the command with exit code 2
and a one-line message naming the bad value; nothing prints a traceback for user error.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Sequence

from gaits.errors import SnakectlError

#: sub-command name → module under ``snakectl.commands`` that registers it
SUBCOMMANDS: dict[str, str] = {
    "gait": "snakectl.commands.gait",
    "can": "snakectl.commands.can",
    "upload": "snakectl.commands.upload",
    "cmd": "snakectl.commands.cmd",
    "status": "snakectl.commands.status",
    "router": "snakectl.commands.router",
    "plan": "snakectl.commands.plan",
    "planner": "snakectl.commands.planner",
    "run": "snakectl.commands.run",
    "sim": "snakectl.commands.sim",
    "sweep": "snakectl.commands.sweep",
    "scenario": "snakectl.commands.scenario",
    "security": "snakectl.commands.security",
    "validate": "snakectl.commands.validate",
    "compare": "snakectl.commands.compare",
    "tables": "snakectl.commands.tables",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="snakectl",
        description="Gaits, dynamics, planning and the onboard controller of a 12-joint "
        "snake robot (Turn-in-Place and Rectilinear gaits).",
    )
    parser.add_argument("--robot", metavar="FILE",
                        help="robot description (default: $SNAKECTL_ROBOT, else "
                        "config/robot.toml)")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module in SUBCOMMANDS.values():
        importlib.import_module(module).register(sub)
    return parser


_NEGATIVE_VALUE = re.compile(r"^-(\d|\.\d)")


def join_negative_values(argv: Sequence[str]) -> list[str]:
    """``--curvature -1e-3`` → ``--curvature=-1e-3``: argparse takes ``-1e-3`` (and
    ``-1000,200,0``) for an option, not a value, unless it is joined with ``=``."""
    out: list[str] = []
    for tok in argv:
        if (out and out[-1].startswith("--") and "=" not in out[-1]
                and _NEGATIVE_VALUE.match(tok)):
            out[-1] = f"{out[-1]}={tok}"
        else:
            out.append(tok)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(join_negative_values(sys.argv[1:] if argv is None else argv))
    try:
        return int(args.run(args) or 0)
    except SnakectlError as exc:
        print(f"snakectl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `snakectl gait ... --json | head`
        return 0
