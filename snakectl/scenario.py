"""The scenario runner: plan, upload over Zenoh, the daemon tracks against the simulated robot.

:func:`run_lockstep` is the whole robot in one process on a simulated clock (the default of
``snakectl scenario``): the daemon (controller, CAN master, Zenoh) exactly as ``snakectl
run`` builds it, the simulated robot (:class:`sim.robot.SimRobot`: drives on an in-process
CAN bus, articulated body, pose stream) in lockstep with it, and an operator session that
uploads the plan and sends ``start`` over Zenoh on loopback. The CAN bus is a setting
(:attr:`RunSettings.can_interface`): ``lockstep`` (the default, :mod:`drivers.lockstep_bus`)
hands every frame to the other side before its send returns, so the drives have answered
a SYNC when the master's write returns; ``virtual`` (python-can's) goes through queues and
notifier threads, and the runner waits for the answers. The frames and the protocol are
the same on both, and so is the run. Each control cycle:

1. the clock is set to ``t``; the daemon steps (reads the TPDOs of the last SYNC, tracks,
   writes RPDOs and SYNC);
2. the runner waits until every answering drive's TPDO for that SYNC has reached the
   master, runs the drives' timers, moves the body one period by the positions the drives
   reached, and publishes the poses due; it waits until the daemon has received them.

Nothing waits on wall time, so a run is as fast as the machine and the same twice.
The run stops when the daemon reports the plan done, at the time limit, or a second after
a fault. Faults (:class:`Fault`) are injected at simulated times and reported.
"""

from __future__ import annotations

import itertools
import math
import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from drivers import messages as m
from drivers.canbus import CanBusConfig, open_bus
from drivers.cia402_master import Cia402Master, MasterConfig
from drivers.clock import SimClock
from drivers.recorder import Recorder
from drivers.zenoh_bus import ZenohConfig, declare_publisher, keys, open_session, request
from firmware_host.controller import Controller, ControllerConfig
from firmware_host.daemon import Daemon, DaemonSettings
from firmware_host.hardware import CanHardware
from firmware_host.loop import SimulatedLoop
from gaits.maps import GaitMaps
from gaits.robot import Robot
from gaits.table import JointTable
from planner.plan import Plan
from planner.world import OccupancyGrid
from sim.drives import SimDriveSet
from sim.dynamics import Model
from sim.robot import LockstepError, PoseStreamConfig, SimRobot
from sim.robot_physics import RobotPhysics
from sim.scenario import Clearance, Sample, ScenarioResult, SeriesPoint

_channels = itertools.count()

#: a plan that fails validation, for the malformed-upload fault
MALFORMED_PLAN = b'{"version": "snakectl.plan/0", "robot": 7, "waypoints": [{"t_s": -1}]}'


@dataclass(frozen=True)
class Fault:
    """A fault injected at simulated time ``at_s``: ``pose_drop`` (no pose for ``value``
    seconds), ``kill`` (drive node ``value`` falls silent), ``bad_plan`` (a malformed plan is
    uploaded)."""

    kind: str
    at_s: float
    value: float = 0.0

    KINDS = ("pose_drop", "kill", "bad_plan")

    @classmethod
    def parse(cls, text: str) -> Fault:
        """``pose_drop@T:SECONDS``, ``kill@T:NODE``, ``bad_plan@T``."""
        try:
            kind, rest = text.split("@", 1)
            at, _, value = rest.partition(":")
            f = cls(kind.strip(), float(at), float(value) if value else 0.0)
        except ValueError:
            f = None
        if f is None or f.kind not in cls.KINDS or f.at_s < 0:
            raise ValueError(f"fault {text!r}: expected pose_drop@T:SECONDS, kill@T:NODE or "
                             "bad_plan@T (T in simulated seconds)")
        return f


@dataclass(frozen=True)
class RunSettings:
    """Settings of a lockstep run (defaults: the daemon's, the robot's rate)."""

    time_limit_s: float
    rate_hz: float = 100.0
    seed: int = 0
    goal_tolerance_mm: float = 150.0
    sample_hz: float = 4.0  # trajectory samples (the JSON); ≥ 2 Hz
    series_hz: float = 10.0  # samples for the pictures
    pose: PoseStreamConfig = field(default_factory=PoseStreamConfig)
    pose_timeout_s: float = 0.5
    model: Model = field(default_factory=Model)
    faults: tuple[Fault, ...] = ()
    record: Path | None = None
    lockstep_timeout_s: float = 5.0
    #: the simulated body's step rate: 50 Hz (20 ms) is the resolution the maps were swept
    #: at (200 steps a cycle: 25 ms Turn-in-Place, 20 ms Rectilinear) and saves a third of
    #: a lockstep cycle's work; the drives still run every control cycle. Must divide rate_hz.
    body_rate_hz: float = 50.0
    # the CAN bus between the daemon's master and the simulated drives: python-can
    # interface name (drivers.canbus.open_bus); "lockstep" delivers every frame before its
    # send returns, "virtual" through python-can's queues and notifier threads
    can_interface: str = "lockstep"
    # where the simulated robot publishes its poses: "shared", on the daemon's own Zenoh
    # session, whose pose subscriber then runs on the publishing thread (DaemonSettings
    # .pose_direct): the daemon has each pose before the put returns; "own", on a session of
    # its own connected over TCP loopback, as a motion-capture process would (a thread
    # handoff and ~0.1-0.3 ms of latency per pose, which the runner waits out)
    pose_session: str = "shared"

    def __post_init__(self) -> None:
        if self.pose_session not in ("shared", "own"):
            raise ValueError(f"pose_session = {self.pose_session!r}: must be shared or own")


def free_endpoint() -> str:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def body_every(s: RunSettings) -> int:
    """Control cycles per body step.

    Raises:
        ValueError: the body's rate does not divide the control rate.
    """
    n = s.rate_hz / s.body_rate_hz if s.body_rate_hz > 0 else math.nan
    if not (math.isfinite(n) and n >= 1.0 and abs(n - round(n)) < 1e-9):
        raise ValueError(f"body_rate_hz = {s.body_rate_hz!r}: must divide the control rate "
                         f"rate_hz = {s.rate_hz!r} (e.g. {s.rate_hz / 2:g} or {s.rate_hz:g})")
    return round(n)


def gait_switches(records: list[tuple[str | None, str]]) -> int:
    """Changes of the running gait while a plan runs (blends and holds do not count)."""
    n, last = 0, None
    for gait, mode in records:
        if mode != "plan" or gait is None:
            continue
        if last is not None and gait != last:
            n += 1
        last = gait
    return n


def run_lockstep(robot: Robot, grid: OccupancyGrid, plan: Plan, plan_payload: bytes,
                 goal: tuple[float, float], tables: dict[str, JointTable], maps: GaitMaps,
                 eds: str | os.PathLike[str], settings: RunSettings,
                 progress: Callable[[float, float, float], None] | None = None
                 ) -> ScenarioResult:
    """Run a plan on the whole simulated robot in lockstep (see the module doc).

    ``progress(sim_time_s, time_limit_s, distance_to_goal_mm)`` is called every 10 s of
    simulated time, for a long run's progress line.

    Raises:
        LockstepError: frames or poses did not arrive (a stack problem, not the robot's).
        ZenohError: Zenoh could not open on loopback.
    """
    wall0 = time.perf_counter()
    s = settings
    clock = SimClock()
    channel = f"scenario-{os.getpid()}-{next(_channels)}"
    can_cfg = CanBusConfig(s.can_interface, channel)
    drives = SimDriveSet(open_bus(can_cfg), robot, eds, clock=clock, seed=s.seed).start()
    master = Cia402Master(open_bus(can_cfg), robot, eds,
                          MasterConfig(rate_hz=s.rate_hz, heartbeat_timeout_s=0.3),
                          clock=clock, sleep=clock.sleep)
    endpoint = free_endpoint()
    name = robot.name
    k = keys(name)
    session = open_session(ZenohConfig(robot=name, listen=(endpoint,)))
    robot_session = (open_session(ZenohConfig(robot=name, connect=(endpoint,), listen=()))
                     if s.pose_session == "own" else None)
    operator = open_session(ZenohConfig(robot=name, connect=(endpoint,), listen=()))
    # The daemon's log, written on this thread: the daemon on a robot hands it to a thread
    # of its own (RecorderThread) so that its loop never waits for the disk; in lockstep
    # there is no deadline to miss, and the handoff of every message costs more than the
    # write (~0.3 ms a cycle). Flushed every 0.5 s of log time like the daemon's, without
    # fsync: a run that is killed keeps what was flushed (fsync guards against power loss,
    # and at 10× real time would come 20 times a second).
    recorder = (Recorder(s.record, metadata={"robot": name}, fsync=False)
                if s.record is not None else None)
    daemon = None
    try:
        master.bring_up()
        w0 = plan.waypoints[0]
        physics = RobotPhysics(robot, s.model, (w0.x_mm, w0.y_mm, math.radians(w0.theta_deg)),
                               drives.positions_rad())
        controller = Controller(robot, CanHardware(master), tables, maps,
                                ControllerConfig(rate_hz=s.rate_hz,
                                                 pose_timeout_s=s.pose_timeout_s))
        loop = SimulatedLoop(s.rate_hz)
        daemon = Daemon(controller, session, recorder, clock, loop.stats.summary,
                        DaemonSettings(pose_direct=s.pose_session == "shared")).open()
        controller.configure(clock())
        pose_pub = declare_publisher(robot_session or session, k.pose, m.Pose)
        if not pose_pub.wait_matched(5.0):
            raise LockstepError("the daemon's pose subscriber was not seen within 5 s")
        sim = SimRobot(drives, physics, pose_pub.put, s.pose, body_every(s))
        for f in s.faults:
            if f.kind == "pose_drop":
                sim.poses.drop(f.at_s, f.value)
        # the first pose before anything moves, as a motion-capture system would give it
        _publish_and_wait(sim, controller, clock, s.lockstep_timeout_s)
        reply = m.decode(request(operator, k.plan, plan_payload, 10.0), m.PlanReply)
        if not reply.accepted:
            raise LockstepError(f"the daemon rejected the plan: {reply.reasons}")
        cmd = m.decode(request(operator, k.cmd, m.encode(m.Command(cmd="start")), 10.0),
                       m.CommandReply)
        if not cmd.ok:
            raise LockstepError(f"the daemon refused start: {cmd.error}")
        return _run(sim, daemon, master, drives, clock, loop, operator, grid, goal, plan, s,
                    wall0, progress)
    finally:
        if daemon is not None:
            daemon.close()
        master.close()
        drives.close()
        for sess in (operator, robot_session, session):
            if sess is not None:
                sess.close()
        if recorder is not None:
            recorder.close()


def _publish_and_wait(sim: SimRobot, controller: Controller, clock: SimClock,
                      timeout_s: float) -> None:
    before = sim.published
    sim._publish_due()
    if sim.published > before:
        _wait_pose(controller, clock(), timeout_s)


def _wait_pose(controller: Controller, t_s: float, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while controller.pose_received_s < t_s - 1e-9:
        if time.monotonic() > deadline:
            raise LockstepError(f"the pose published at t = {t_s:.3f} s did not reach the "
                                f"daemon within {timeout_s} s")
        time.sleep(2e-5)


def _run(sim: SimRobot, daemon: Daemon, master: Cia402Master, drives: SimDriveSet,
         clock: SimClock, loop: SimulatedLoop, operator: Any, grid: OccupancyGrid,
         goal: tuple[float, float], plan: Plan, s: RunSettings, wall0: float,
         progress: Callable[[float, float, float], None] | None = None) -> ScenarioResult:
    controller = daemon.controller
    k = keys(controller.robot.name)
    clear = Clearance(grid.blocked, grid.resolution_mm, grid.origin_mm,
                      0.5 * controller.robot.body_width_mm)
    dt = loop.period_s
    samples: list[Sample] = []
    series: list[SeriesPoint] = []
    gaits: list[tuple[str | None, str]] = []
    modes: list[tuple[float, str, str]] = []
    pending = sorted(s.faults, key=lambda f: f.at_s)
    fault_reports: list[dict[str, Any]] = []
    min_clear = math.inf
    collisions = 0
    next_sample = 0.0
    next_series = 0.0
    end = "time_limit"
    fault_at: float | None = None
    nodes = {n.id: n for n in master.nodes}

    def seen(node_id: int) -> bool:
        return nodes[node_id].tpdo_seen_sync == master.sync_count

    last: dict[str, Any] = {}

    def cycle(t: float) -> None:
        clock.set(t)
        rec = daemon.step(t)
        last["rec"] = rec

    def between(t: float, h: float) -> None:
        sim.wait_answered(master.sync_count, seen, s.lockstep_timeout_s)
        clock.set(t + h)
        before = sim.published
        sim.step(t, h)
        if sim.published > before:
            _wait_pose(controller, t + h, s.lockstep_timeout_s)

    next_progress = 10.0
    while loop.t_s < s.time_limit_s - 1e-9:
        t = loop.t_s
        while pending and pending[0].at_s <= t + 1e-9:
            f = pending.pop(0)
            fault_reports.append(_inject(f, t, drives, operator, k))
        loop.run(cycle, dt, between)
        rec = last["rec"]
        gaits.append((rec.gait, rec.mode))
        modes.append((rec.t_s, rec.mode, rec.state))
        t_new = loop.t_s
        if t_new >= next_sample - 1e-9:
            next_sample += 1.0 / s.sample_hz
            pts = sim.physics.links_xy_mm()
            c = clear.of_chain(pts)
            min_clear = min(min_clear, c)
            collisions += int(c < 0.0)
            samples.append(Sample(t_new, sim.physics.pose_mm_deg, pts))
        if progress is not None and t_new >= next_progress - 1e-9:
            next_progress += 10.0
            px, py, _ = sim.physics.pose_mm_deg
            progress(t_new, s.time_limit_s, math.hypot(px - goal[0], py - goal[1]))
        if t_new >= next_series - 1e-9:
            next_series += 1.0 / s.series_hz
            series.append(SeriesPoint(t_new, sim.physics.pose_mm_deg[2],
                                      math.degrees(float(sim.physics.xi[2])), rec.gait,
                                      rec.param, rec.mode))
        if rec.mode == "done":
            end = "goal"
            break
        if rec.state == "fault" and fault_at is None:
            fault_at = t_new
        if fault_at is not None and t_new - fault_at >= 1.0:
            end = "fault"
            break
    pts = sim.physics.links_xy_mm()
    if not samples or samples[-1].t_s < loop.t_s - 1e-9:
        c = clear.of_chain(pts)
        min_clear = min(min_clear, c)
        collisions += int(c < 0.0)
        samples.append(Sample(loop.t_s, sim.physics.pose_mm_deg, pts))
    x, y, _ = sim.physics.pose_mm_deg
    err = math.hypot(x - goal[0], y - goal[1])
    _report_faults(fault_reports, modes, controller)
    return ScenarioResult(
        reached=err <= s.goal_tolerance_mm, final_error_mm=err, collisions=collisions,
        min_clearance_mm=min_clear, sim_time_s=loop.t_s,
        wall_time_s=time.perf_counter() - wall0, gait_switches=gait_switches(gaits),
        trajectory=samples, series=series, faults=fault_reports if s.faults else None, end=end,
        end_detail="; ".join(controller.faults) if end == "fault" else "",
        plan_duration_s=plan.duration_s)


def _inject(f: Fault, t: float, drives: SimDriveSet, operator: Any, k: Any) -> dict[str, Any]:
    rep: dict[str, Any] = {"kind": f.kind, "at_s": round(t, 3)}
    if f.kind == "pose_drop":
        rep["duration_s"] = f.value  # the stream drops it (set up before the run)
    elif f.kind == "kill":
        drives.kill(int(f.value))
        rep["node"] = int(f.value)
    elif f.kind == "bad_plan":
        reply = m.decode(request(operator, k.plan, MALFORMED_PLAN, 10.0), m.PlanReply)
        rep["accepted"] = reply.accepted
        rep["reasons"] = [f"{p.field}: {p.problem}" for p in reply.reasons]
    return rep


def _report_faults(reports: list[dict[str, Any]], modes: list[tuple[float, str, str]],
                   controller: Controller) -> None:
    """What the daemon did after each fault, read from its cycle records."""
    for rep in reports:
        t0 = rep["at_s"]
        after = [(t, mode, state) for t, mode, state in modes if t >= t0]
        if rep["kind"] == "pose_drop":
            held = [t for t, mode, _ in after if mode == "no_pose"]
            rep["held_from_s"] = round(held[0], 3) if held else None
            rep["held_until_s"] = round(held[-1], 3) if held else None
            resumed = [t for t, mode, _ in after if held and t > held[-1] and mode == "plan"]
            rep["resumed_at_s"] = round(resumed[0], 3) if resumed else None
            rep["outcome"] = ("held, then resumed" if held and resumed else
                              "held, not resumed" if held else "not held")
        elif rep["kind"] == "kill":
            faulted = [t for t, _, state in after if state == "fault"]
            rep["fault_at_s"] = round(faulted[0], 3) if faulted else None
            rep["faults"] = list(controller.faults)
            named = any(f"node {rep['node']}" in x for x in controller.faults)
            rep["outcome"] = ("fault reported, naming the node" if faulted and named else
                              "fault reported" if faulted else "no fault")
        elif rep["kind"] == "bad_plan":
            window = [mode for t, mode, _ in after if t <= t0 + 1.0]
            rep["motion_continued"] = bool(window) and all(mode == "plan" for mode in window)
            rep["outcome"] = ("rejected, motion continued" if not rep["accepted"]
                              and rep["motion_continued"] else "not as specified")
