"""``snakectl status [--follow]``: print the daemon's status messages.

Without ``--follow``: the next status message, then exit. With it: every message as it
comes, until ``--count`` messages, Ctrl-C, or ``--timeout`` seconds without one (exit code
4 — the daemon stopped publishing or is not there). ``--json`` prints one JSON object per
line, as published.

``--all``: every robot that is up on the bus (its daemon's ``snake/NAME/alive`` token: a
router serves several), each with its latest status if one comes within ``--timeout``
(sorted by name); with ``--json`` one object ``{"robots": [{"robot": NAME, "status":
{...} or null}, ...]}``.

Exit codes: 0 ok, 2 user error, 4 no status within ``--timeout`` (with ``--all``: no robot
up), or nothing listening at ``--connect``.
"""

from __future__ import annotations

import argparse
import queue
import sys
from typing import TYPE_CHECKING

from snakectl.commands import _bus

if TYPE_CHECKING:
    import zenoh

    from drivers.messages import Status


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "status", help="print the daemon's status (once, or --follow)",
        description="Subscribe to snake/NAME/status and print the daemon's status messages. "
        "Exit codes: 0 ok, 2 user error, 4 no status within --timeout.")
    p.add_argument("--follow", action="store_true",
                   help="keep printing messages as they come (Ctrl-C to stop)")
    p.add_argument("--count", type=int, metavar="N",
                   help="with --follow: stop after N messages")
    p.add_argument("--all", action="store_true",
                   help="list every robot that is up (its snake/NAME/alive token), each with "
                   "its latest status; with --json one object {\"robots\": [...]}")
    _bus.add_bus_options(p, 5.0, "print each message as one JSON object per line")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import msgspec

    from drivers.messages import Status
    from drivers.zenoh_bus import subscribe
    from drivers.zenoh_config import keys
    from gaits.errors import check_range

    if args.all:
        if args.follow or args.count is not None:
            _bus.fail(args, "--all lists the robots once: not with --follow or --count")
            return 2
        return run_all(args)
    name = _bus.robot_name(args)
    timeout_s = _bus.check_timeout(args)
    count = 1 if not args.follow else args.count
    if count is not None:
        count = int(check_range("--count", count, 1, 1e12, "messages"))
    session = _bus.open_client(args, name)
    if session is None:
        return _bus.EXIT_TIMEOUT
    key = keys(name).status
    inbox: queue.Queue[Status] = queue.Queue()
    sub = subscribe(session, key, Status, inbox.put)
    shown = 0
    try:
        while count is None or shown < count:
            try:
                msg = inbox.get(timeout=timeout_s)
            except queue.Empty:
                what = "no status" if shown == 0 else "no further status"
                _bus.fail(args, f"{what} on {key} within {timeout_s:g} s (from {args.connect}"
                          + (f"; {sub.malformed} malformed message(s) ignored"
                             if sub.malformed else "") + ")" + _bus.refused_hint(args))
                return _bus.EXIT_TIMEOUT
            if args.json:
                sys.stdout.write(msgspec.json.encode(msg).decode() + "\n")
            else:
                print(format_status(msg))
            sys.stdout.flush()
            shown += 1
    except KeyboardInterrupt:
        pass
    finally:
        sub.close()
        session.close()
        if sub.malformed:
            _bus.fail(args, f"{sub.malformed} malformed status message(s) ignored; last: "
                      f"{sub.last_error}")
    return _bus.EXIT_OK


def run_all(args: argparse.Namespace) -> int:
    """``--all``: the robots whose token is up, with the latest status of each."""
    import json
    import threading
    import time

    import msgspec

    from drivers.messages import MessageError, Status, decode
    from drivers.zenoh_bus import alive_robots

    timeout_s = _bus.check_timeout(args)
    # the session's name only: no robot's keys are used but those of the wildcard
    session = _bus.open_client(args, args.robot_name or "fleet")
    if session is None:
        return _bus.EXIT_TIMEOUT
    latest: dict[str, Status] = {}
    malformed: dict[str, int] = {}
    lock = threading.Lock()

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr).split("/")
        robot = key[1] if len(key) == 3 else str(sample.key_expr)
        try:
            msg = decode(sample.payload.to_bytes(), Status)
        except MessageError:
            with lock:
                malformed[robot] = malformed.get(robot, 0) + 1
            return
        with lock:
            latest[robot] = msg

    deadline = time.monotonic() + timeout_s
    sub = session.declare_subscriber("snake/*/status", on_sample)
    try:
        names = alive_robots(session, timeout_s)
        while time.monotonic() < deadline:
            with lock:
                if all(n in latest for n in names):
                    break
            time.sleep(0.02)
    finally:
        sub.undeclare()
        session.close()
    with lock:
        rows = [(n, latest.get(n)) for n in names]
    if args.json:
        doc = {"robots": [{"robot": n, "status": None if s is None else msgspec.to_builtins(s)}
                          for n, s in rows]}
        sys.stdout.write(json.dumps(doc) + "\n")
    else:
        for n, s in rows:
            print(f"{n:<16} " + (format_status(s) if s is not None else
                                 f"up, no status within {timeout_s:g} s"))
    for n, count in sorted(malformed.items()):
        _bus.fail(args, f"{count} malformed status message(s) of {n} ignored")
    if not names:
        _bus.fail(args, f"no robot is up on the bus (no snake/*/alive token within "
                  f"{timeout_s:g} s, from {args.connect})" + _bus.refused_hint(args))
        return _bus.EXIT_TIMEOUT
    return _bus.EXIT_OK


def format_status(s: Status) -> str:
    """One line: time, state (and what the cycle does), gait, plan progress, the drives
    (how many in operation enabled; the others named), loop statistics, faults."""
    gait = f"{s.gait} {s.param:g}" if s.gait is not None and s.param is not None else "-"
    plan = (f"{s.plan_id} wp {s.waypoint if s.waypoint is not None else '-'}"
            if s.plan_id else "-")
    lp = s.loop
    faults = "; ".join(s.faults) if s.faults else "none"
    state = s.state + (f"/{s.mode}" if s.mode else "")
    drives = "-"
    if s.drives:
        on = sum(d.state == "operation enabled" for d in s.drives)
        others = [f"{d.node}:{'lost' if d.lost else d.state}"
                  for d in sorted(s.drives, key=lambda d: not d.lost)  # the lost first
                  if d.state != "operation enabled"]
        kinds = {d.state for d in s.drives}
        drives = (f"{on}/{len(s.drives)} enabled" if len(kinds) > 1 or on
                  else f"all {s.drives[0].state}")
        if others and len(kinds) > 1:
            drives += " (" + ", ".join(others[:4]) + (", …" if len(others) > 4 else "") + ")"
    return (f"t {s.t_s:10.3f} s  {state:<18}  gait {gait:<16}  plan {plan:<14}  "
            f"drives {drives}  loop {lp.period_ms_mean:.2f}/{lp.period_ms_max:.2f} ms, "
            f"compute p99 {lp.compute_ms_p99:.3f} ms, overruns {lp.overruns}/{lp.cycles}  "
            f"faults: {faults}")
