"""``snakectl planner serve|request|cancel``: the planning service on the bus, and its client.

    snakectl planner serve --scenario rooms --workers 2 --connect tcp/127.0.0.1:7447
    snakectl planner request --robot snake1 --goal 9000 6500 [--heading 90] [--json]
    snakectl planner cancel REQUEST_ID

``serve`` plans for every robot that is up on the bus: a request names a robot and a goal
(and optionally a map); the service takes the robot's pose from its daemon's status (its
estimate), its description and maps from ``snake/<robot>/description``, plans in worker
processes (the pipeline of ``snakectl plan``), checks the plan as the daemon will, uploads
it to the daemon and answers with the plan id and duration. Progress goes out on
``snake/planner/progress/<request_id>``. The occupancy maps it plans on are given at start
(``--map FILE.yaml``, ``--scenario NAME``; each known by its name, the first the default),
or sent in a request. It runs until Ctrl-C or SIGTERM. See docs/fleet.md.

``request`` sends one request, prints each progress step as it comes and then the answer
(``--json``: one JSON object per line, the progress messages then the answer). Exit codes:
0 the plan was stored by the robot's daemon (or, with ``--no-upload``, made and checked),
2 user error, 3 refused (every reason printed), 4 no answer within ``--timeout``.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from snakectl.commands import _bus


def register(sub: Any) -> None:
    p = sub.add_parser("planner", help="the planning service: serve, request, cancel",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    cmds = p.add_subparsers(dest="planner_command", metavar="{serve,request,cancel}",
                            required=True)

    s = cmds.add_parser(
        "serve", help="run the planning service (until Ctrl-C)",
        description="Serve plan requests on snake/planner/request for every robot up on the "
        "bus: its pose from its status, its description and maps from its daemon, the plan "
        "made in --workers processes, checked as its daemon checks, uploaded to it. Prints "
        "one line when ready, one per finished request.")
    s.add_argument("--map", action="append", default=[], metavar="FILE.yaml",
                   help="a ROS map_server map to plan on, known by its file name without "
                   ".yaml (repeat for more; the first given is the default)")
    s.add_argument("--scenario", action="append", default=[], metavar="NAME",
                   help="a scenario's map (scenarios/NAME.scenario.yaml), known by the "
                   "scenario's name (repeatable)")
    s.add_argument("--workers", type=int, default=2, metavar="N",
                   help="planning processes (default 2: planning is CPU-bound, one core each)")
    s.add_argument("--max-active", type=int, default=16, metavar="N",
                   help="requests in hand at once, queued or running (default 16); more are "
                   "answered 'busy'")
    s.add_argument("--upload-timeout", type=float, default=10.0, metavar="S",
                   help="seconds a daemon may take to answer an upload (default 10)")
    s.add_argument("--fleet-config", metavar="FILE.toml",
                   help="the fleet's settings the schedule reads (tracking_error_p99_mm, "
                   "margin_mm, max_delay_s; default config/fleet.toml)")
    s.add_argument("--margin", type=float, metavar="MM",
                   help="the clearance the schedule keeps between two robots' widened "
                   "bodies (default the fleet file's margin_mm, else 100)")
    s.add_argument("--no-schedule", action="store_true",
                   help="do not keep the fleet's schedule (plans are not checked against "
                   "each other: one robot, or robots that cannot meet)")
    s.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint of a daemon or a router to connect to (repeat for "
                   f"several daemons; default {_bus.DEFAULT_ENDPOINT} without "
                   "--zenoh-config)")
    s.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                   help="zenoh endpoint to listen on as well (default: none)")
    _bus.add_zenoh_config_option(s)
    s.set_defaults(run=run_serve)

    r = cmds.add_parser(
        "request", help="ask the planning service to plan and upload for a robot",
        description="Send a plan request to snake/planner/request, print its progress and "
        "the answer. Exit codes: 0 accepted, 2 user error, 3 refused or failed, 4 no answer "
        "within --timeout.")
    r.add_argument("--goal", nargs=2, type=float, required=True, metavar=("X_MM", "Y_MM"),
                   help="goal position, mm, in the map's frame")
    r.add_argument("--heading", type=float, metavar="DEG",
                   help="the heading to end with (a turn in place at the goal)")
    r.add_argument("--map", metavar="NAME|FILE.yaml", help="a map of the service by name, or "
                   "a map_server file sent with the request (default: the service's)")
    r.add_argument("--request-id", metavar="ID", help="the request's id (default: the "
                   "service makes one)")
    r.add_argument("--tracking-margin", type=float, metavar="MM",
                   help="extra clearance the planner keeps where there is room")
    r.add_argument("--no-upload", action="store_true",
                   help="plan and check only; nothing is sent to the robot")
    _bus.add_bus_options(r, 60.0, "print each progress message and the answer as JSON lines")
    r.set_defaults(run=run_request)

    c = cmds.add_parser("cancel", help="cancel a plan request by its id",
                        description="Cancel a request of the planning service: its plan is "
                        "not uploaded. Exit codes: 0 cancelled, 3 not (unknown, or final).")
    c.add_argument("request_id", metavar="REQUEST_ID")
    _bus.add_bus_options(c, 5.0, "print the reply as one JSON object")
    c.set_defaults(run=run_cancel)


def _load_maps(args: argparse.Namespace) -> dict[str, Any]:
    from pathlib import Path

    from snakectl.mapfiles import load_occupancy_map, load_scenario

    out: dict[str, Any] = {}
    for path in args.map:
        out[Path(path).stem] = load_occupancy_map(path)
    for name in args.scenario:
        sc, grid = load_scenario(name)
        out[sc.name] = grid
    return out


def run_serve(args: argparse.Namespace) -> int:
    import os
    import signal
    import threading
    from pathlib import Path

    from drivers.zenoh_config import ZenohConfig, ZenohError, open_session
    from snakectl.planner_service import PlannerService, ServiceSettings

    from gaits.errors import ConfigError
    from planner.schedule import FleetSchedule
    from snakectl.config import load_fleet_settings, load_robot

    settings = ServiceSettings(workers=args.workers, max_active=args.max_active,
                               upload_timeout_s=args.upload_timeout)
    maps = _load_maps(args)
    schedule = None
    if not args.no_schedule:
        try:
            schedule = FleetSchedule(load_robot(getattr(args, "robot", None)),
                                     load_fleet_settings(args.fleet_config,
                                                         margin_mm=args.margin))
        except ConfigError as exc:
            _bus.fail(args, str(exc))
            return 2
    path = args.zenoh_config or os.environ.get(_bus.ZENOH_CONFIG_ENV) or None
    if path:
        cfg = ZenohConfig.from_file(Path(path), robot="planner",
                                    connect=args.connect[0] if args.connect else None)
    else:
        cfg = ZenohConfig(robot="planner", mode="peer",
                          connect=tuple(args.connect or [_bus.DEFAULT_ENDPOINT]),
                          listen=tuple(args.listen))
    try:
        session = open_session(cfg)
    except ZenohError as exc:
        _bus.fail(args, str(exc))
        return _bus.EXIT_TIMEOUT
    stop = threading.Event()
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: stop.set())
    def finished(a: Any) -> None:
        why = "; ".join(f"{r.field} = {r.value!r}: {r.problem}" for r in a.reasons[:3])
        print(f"{a.request_id} {a.robot}: {a.state}"
              + (f", plan {a.plan_id}, {a.duration_s or 0:.1f} s" if a.accepted else "")
              + (f" (waits {a.wait_s:.1f} s for the fleet)" if a.wait_s else "")
              + (f" ({why})" if why else ""), flush=True)

    try:
        with PlannerService(session, maps, settings=settings, on_final=finished,
                            schedule=schedule) as svc:
            sched = ("no schedule" if schedule is None else
                     f"schedule: tracking error {schedule.settings.tracking_error_mm:g} mm, "
                     f"margin {schedule.settings.margin_mm:g} mm")
            print(f"planner service ready: {settings.workers} worker(s), maps "
                  f"{', '.join(maps) or '(none: requests carry theirs)'}; {sched}; "
                  f"{cfg.describe()}", flush=True)
            stop.wait()
            print(f"planner service stopping: {svc.counts}", flush=True)
    finally:
        session.close()
    return 0


def _map_field(value: str | None) -> Any:
    """A map name, or the document of a map_server file."""
    if value is None or not value.endswith((".yaml", ".yml")):
        return value
    from snakectl.mapfiles import load_occupancy_map

    grid = load_occupancy_map(value)
    rows = tuple("".join("#" if b else "." for b in row) for row in grid.blocked)
    return {"name": grid.name, "resolution_mm": grid.resolution_mm,
            "origin_mm": list(grid.origin_mm), "rows": list(rows)}


def run_request(args: argparse.Namespace) -> int:
    import queue
    import threading

    import msgspec

    from drivers import fleet_messages as fm
    from drivers import messages as m
    from drivers.zenoh_bus import subscribe

    robot = _bus.robot_name(args)
    _bus.check_timeout(args)  # a bad --timeout is refused before anything else
    options: dict[str, Any] = {"upload": not args.no_upload}
    if args.tracking_margin is not None:
        options["tracking_margin_mm"] = args.tracking_margin
    goal: dict[str, Any] = {"x_mm": args.goal[0], "y_mm": args.goal[1]}
    if args.heading is not None:
        goal["theta_deg"] = args.heading
    body: dict[str, Any] = {"robot": robot, "goal": goal, "options": options,
                            "request_id": args.request_id or _new_id()}
    if args.map is not None:
        body["map"] = _map_field(args.map)
    try:  # the same checks the service applies: a NaN or a bad name is refused here
        req = msgspec.convert(body, fm.PlanRequest)
        payload = m.encode(req)
    except (msgspec.ValidationError, m.MessageError) as exc:
        from gaits.errors import ConfigError

        raise ConfigError("request", None, str(exc)) from None
    session = _bus.open_client(args, robot)
    if session is None:
        return _bus.EXIT_TIMEOUT
    steps: queue.Queue[fm.PlanProgress] = queue.Queue()
    assert req.request_id is not None
    sub = subscribe(session, fm.progress_key(req.request_id), fm.PlanProgress, steps.put)
    out: list[Any] = []
    asking = threading.Thread(target=lambda: out.append(_bus.ask(
        args, robot, fm.PLANNER_REQUEST, payload, fm.PlanAnswer, "plan answer",
        session=session)), daemon=True)

    def show(p: fm.PlanProgress) -> None:
        if args.json:
            sys.stdout.write(msgspec.json.encode(p).decode() + "\n")
        elif p.state not in ("done", "failed", "cancelled"):  # the answer says those
            print(f"{p.request_id}: {p.state}", flush=True)

    try:
        asking.start()
        while asking.is_alive():  # each step printed as it comes
            try:
                show(steps.get(timeout=0.1))
            except queue.Empty:
                pass
        while not steps.empty():
            show(steps.get())
    finally:
        sub.close()
        session.close()
    answer, code = out[0] if out else (None, _bus.EXIT_TIMEOUT)
    if answer is None:
        return code
    if args.json:
        sys.stdout.write(msgspec.json.encode(answer).decode() + "\n")
    elif answer.accepted:
        what = (f"plan {answer.plan_id} stored by robot {answer.robot}" if answer.plan_id
                else "plan made and checked (not uploaded)")
        print(f"{answer.request_id}: {answer.state}: {what}, {answer.waypoints} waypoint(s), "
              f"{answer.duration_s or 0:.1f} s long; planned in {answer.planning_s or 0:.2f} s")
    else:
        print(f"{answer.request_id or '(no id)'}: {answer.state}: {len(answer.reasons)} "
              "reason(s)")
        for reason in answer.reasons:
            print(f"  {reason.field} = {reason.value!r}: {reason.problem}")
    return _bus.EXIT_OK if answer.accepted else _bus.EXIT_REJECTED


def _new_id() -> str:
    import uuid

    return uuid.uuid4().hex[:16]


def run_cancel(args: argparse.Namespace) -> int:
    import msgspec

    from drivers import fleet_messages as fm
    from drivers import messages as m

    name = _bus.robot_name(args)
    payload = m.encode(fm.CancelRequest(request_id=args.request_id))
    reply, code = _bus.ask(args, name, fm.PLANNER_CANCEL, payload, fm.CancelReply,
                           "cancel reply")
    if reply is None:
        return code
    if args.json:
        sys.stdout.write(msgspec.json.encode(reply).decode() + "\n")
    elif reply.cancelled:
        print(f"{reply.request_id}: cancelled")
    else:
        print(f"{reply.request_id}: not cancelled ({reply.state or 'unknown'})")
        for reason in reply.reasons:
            print(f"  {reason.field} = {reason.value!r}: {reason.problem}")
    return _bus.EXIT_OK if reply.cancelled else _bus.EXIT_REJECTED
