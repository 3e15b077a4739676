"""The scenario runner: plan, upload over Zenoh, the daemon tracks against the simulated robot.

:func:`run_lockstep` is the whole robot in one process on a simulated clock (the default of
``snakectl scenario``): the daemon built by :class:`firmware_host.assembly.DaemonAssembly`
(the one assembly ``snakectl run`` uses, with the same configuration defaults), the
simulated robot built by :class:`sim.assembly.SimRobotAssembly` (drives on an in-process
CAN bus, articulated body, pose stream) in lockstep with it, and an operator session that
uploads the plan and sends ``start`` over Zenoh on loopback. This module is the lockstep
harness: it may import both sides and meets them only at public methods (which nodes
answered SYNC n, which nodes are expected to answer, how many poses the daemon has).
The CAN bus is a setting (:attr:`RunSettings.can_interface`): ``lockstep`` (the default,
:mod:`drivers.lockstep_bus`) hands every frame to the other side before its send returns, so
the drives have answered a SYNC when the master's write returns; ``virtual`` (python-can's)
goes through queues and notifier threads, and the runner waits for the answers. The frames
and the protocol are the same on both, and so is the run. Each control cycle:

1. the clock is set to ``t``; the daemon steps (reads the TPDOs of the last SYNC, takes
   what arrived, tracks, writes RPDOs and SYNC);
2. the runner waits until every answering drive's TPDO for that SYNC has reached the
   master, runs the drives' timers, moves the body one period by the positions the drives
   reached, and publishes the poses due; it waits until the daemon has received them.

Nothing waits on wall time, so a run is as fast as the machine and the same twice: the
operator's requests run on threads of their own (a reply comes only from a cycle), and
the runner steps the cycle that takes each one only once it is waiting for it.
The run stops when the daemon reports the plan done, at the time limit, or a second after
a fault. Faults (:class:`Fault`) are injected at simulated times and reported.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import socket
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from drivers import messages as m
from drivers.canbus import CanBusConfig, open_bus
from drivers.cia402_master import Cia402Master
from drivers.clock import SimClock
from drivers.recorder import Recorder
from drivers.zenoh_bus import ZenohConfig, declare_publisher, keys, open_session, request
from firmware_host.assembly import DaemonAssembly, DaemonHandles
from firmware_host.config import DaemonConfig, daemon_config
from firmware_host.controller import Controller, CycleMode, CycleRecord
from firmware_host.daemon import Daemon, DaemonSettings
from firmware_host.lifecycle import LifecycleState as State
from firmware_host.loop import SimulatedLoop
from gaits.maps import GaitMaps
from gaits.robot import Robot
from gaits.table import JointTable
from planner.plan import Plan
from planner.world import OccupancyGrid
from sim.assembly import SimRobotAssembly, SimRobotConfig
from sim.drives import SimDriveSet
from sim.dynamics import Model
from sim.robot import LockstepError, PoseStreamConfig, SimRobot
from sim.scenario import Clearance, Sample, ScenarioResult, SeriesPoint
from snakectl.config import REPO_ROOT

M = TypeVar("M", bound=m.Message)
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
        if mode != CycleMode.PLAN or gait is None:
            continue
        if last is not None and gait != last:
            n += 1
        last = gait
    return n


def lockstep_config(s: RunSettings, eds: str | os.PathLike[str]) -> DaemonConfig:
    """The daemon's configuration for a lockstep run: the defaults of ``snakectl run``
    but for the rate, the pose timeout, the CAN interface (set up by the runner) and plan
    checking on a thread (no process start per run; no deadline to miss)."""
    return daemon_config({"daemon": {"rate_hz": s.rate_hz, "pose_timeout_s": s.pose_timeout_s,
                                     "realtime": False, "plan_check": "thread"},
                          "can": {"interface": s.can_interface, "eds": os.fspath(eds)}},
                         Path.cwd(), REPO_ROOT)


class _Call:
    """A Zenoh request on a thread of its own: the daemon answers it from a cycle, which
    the runner steps meanwhile."""

    def __init__(self, session: Any, key: str, payload: bytes, timeout_s: float = 10.0) -> None:
        self.reply: bytes | None = None
        self.error: Exception | None = None
        self._thread = threading.Thread(target=self._run, args=(session, key, payload,
                                                                timeout_s), daemon=True)
        self._thread.start()

    def _run(self, session: Any, key: str, payload: bytes, timeout_s: float) -> None:
        try:
            self.reply = request(session, key, payload, timeout_s)
        except Exception as exc:
            self.error = exc

    @property
    def done(self) -> bool:
        return not self._thread.is_alive()

    def result(self, type_: type[M], timeout_s: float = 10.0) -> M:
        self._thread.join(timeout_s)
        if self.error is not None:
            raise LockstepError(f"the request failed: {self.error}")
        if self.reply is None:
            raise LockstepError(f"no reply within {timeout_s} s")
        return m.decode(self.reply, type_)


def _await_request(daemon: Daemon, call: _Call, timeout_s: float) -> None:
    """Wait (wall time) until the daemon holds ``call``'s request for the next cycle, or
    the call was answered without one (a rejected plan)."""
    deadline = time.monotonic() + timeout_s
    while daemon.waiting_requests == 0 and not call.done:
        if time.monotonic() > deadline:
            raise LockstepError(f"the daemon did not take a request within {timeout_s} s")
        time.sleep(1e-4)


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
    can_cfg = CanBusConfig(s.can_interface, f"scenario-{os.getpid()}-{next(_channels)}")
    endpoint = free_endpoint()
    name = robot.name
    k = keys(name)
    loop = SimulatedLoop(s.rate_hz)
    w0 = plan.waypoints[0]
    with contextlib.ExitStack() as stack:
        session = open_session(ZenohConfig(robot=name, listen=(endpoint,)))
        stack.callback(session.close)
        client = ZenohConfig(robot=name, connect=(endpoint,), listen=())
        robot_session = open_session(client) if s.pose_session == "own" else None
        if robot_session is not None:
            stack.callback(robot_session.close)
        operator = open_session(client)
        stack.callback(operator.close)
        # The daemon's log, written on the loop's thread: the daemon on a robot hands it to
        # a thread of its own (RecorderThread) so that its loop never waits for the disk; in
        # lockstep there is no deadline to miss, and the handoff of every message costs more
        # than the write (~0.3 ms a cycle). Flushed every 0.5 s of log time like the
        # daemon's, without fsync: a run that is killed keeps what was flushed.
        recorder = (Recorder(s.record, metadata={"robot": name}, fsync=False)
                    if s.record is not None else None)
        if recorder is not None:
            stack.callback(recorder.close)
        pose_pub = declare_publisher(robot_session or session, k.pose, m.Pose)
        stack.callback(pose_pub.close)
        sim = stack.enter_context(SimRobotAssembly(
            robot, open_bus(can_cfg), eds, pose_pub.put,
            SimRobotConfig(start=(w0.x_mm, w0.y_mm, w0.theta_deg), model=s.model,
                           pose=s.pose, seed=s.seed, body_every=body_every(s)),
            clock=clock))
        asm = stack.enter_context(DaemonAssembly(
            robot, lockstep_config(s, eds), tables, maps,
            DaemonHandles(open_can=lambda: open_bus(can_cfg), session=session, clock=clock,
                          sleep=clock.sleep, recorder=recorder, loop_stats=loop.stats.summary),
            settings=DaemonSettings(pose_direct=s.pose_session == "shared")))
        daemon = asm.daemon
        assert daemon is not None and asm.master is not None
        if not pose_pub.wait_matched(5.0):
            raise LockstepError("the daemon's pose subscriber was not seen within 5 s")
        for f in s.faults:
            if f.kind == "pose_drop":
                sim.robot.poses.drop(f.at_s, f.value)
        # the first pose before anything moves, as a motion-capture system would give it
        _publish_and_wait(sim.robot, daemon, s.lockstep_timeout_s)
        lock = _Lockstep(sim.robot, daemon, asm.master, clock, loop, s)
        upload = _Call(operator, k.plan, plan_payload)
        _await_request(daemon, upload, s.lockstep_timeout_s)
        lock.cycle()  # stores the plan
        reply = upload.result(m.PlanReply)
        if not reply.accepted:
            raise LockstepError(f"the daemon rejected the plan: {reply.reasons}")
        start = _Call(operator, k.cmd, m.encode(m.Command(cmd="start")))
        _await_request(daemon, start, s.lockstep_timeout_s)
        result = _run(lock, operator, grid, goal, plan, s, wall0, progress)
        ok = start.result(m.CommandReply)
        if not ok.ok:
            raise LockstepError(f"the daemon refused start: {ok.error}")
        return result


def _publish_and_wait(sim: SimRobot, daemon: Daemon, timeout_s: float) -> None:
    before, got = sim.published, daemon.poses_received
    sim.publish_due()
    _wait_poses(daemon, got + sim.published - before, timeout_s)


def _wait_poses(daemon: Daemon, count: int, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while daemon.poses_received < count:
        if time.monotonic() > deadline:
            raise LockstepError(f"the daemon had {daemon.poses_received} poses, not {count}, "
                                f"after {timeout_s} s")
        time.sleep(2e-5)


class _Lockstep:
    """One control cycle of daemon and simulated robot in step (the module doc's 1–2)."""

    def __init__(self, sim: SimRobot, daemon: Daemon, master: Cia402Master, clock: SimClock,
                 loop: SimulatedLoop, s: RunSettings) -> None:
        self.sim, self.daemon, self.master, self.clock, self.loop, self.s = (
            sim, daemon, master, clock, loop, s)
        self.rec: CycleRecord | None = None

    def _cycle(self, t: float) -> None:
        self.clock.set(t)
        self.rec = self.daemon.step(t)

    def _between(self, t: float, h: float) -> None:
        timeout = self.s.lockstep_timeout_s
        self.sim.wait_answered(self.master.sync_count, self.master.answered, timeout)
        self.clock.set(t + h)
        before, got = self.sim.published, self.daemon.poses_received
        self.sim.step(t, h)
        if self.sim.published > before:
            _wait_poses(self.daemon, got + self.sim.published - before, timeout)

    def cycle(self) -> CycleRecord:
        self.loop.run(self._cycle, self.loop.period_s, self._between)
        assert self.rec is not None
        return self.rec


def _run(lock: _Lockstep, operator: Any, grid: OccupancyGrid, goal: tuple[float, float],
         plan: Plan, s: RunSettings, wall0: float,
         progress: Callable[[float, float, float], None] | None = None) -> ScenarioResult:
    """Cycle until the plan is done, the time limit or a second after a fault; the
    trajectory, the clearance and the fault reports on the way."""
    sim, loop, controller = lock.sim, lock.loop, lock.daemon.controller
    k = keys(controller.robot.name)
    clear = Clearance(grid.blocked, grid.resolution_mm, grid.origin_mm,
                      0.5 * controller.robot.body_width_mm)
    track = _Track(clear)
    gaits: list[tuple[str | None, CycleMode]] = []
    modes: list[tuple[float, CycleMode, State]] = []
    pending = sorted(s.faults, key=lambda f: f.at_s)
    injected: list[tuple[dict[str, Any], _Call | None]] = []
    end = "time_limit"
    fault_at: float | None = None
    next_progress = 10.0
    while loop.t_s < s.time_limit_s - 1e-9:
        t = loop.t_s
        while pending and pending[0].at_s <= t + 1e-9:
            injected.append(_inject(pending.pop(0), t, sim.drives, operator, k))
        rec = lock.cycle()
        gaits.append((rec.gait, rec.mode))
        modes.append((rec.t_s, rec.mode, rec.state))
        t_new = loop.t_s
        track.sample(t_new, sim, rec, s)
        if progress is not None and t_new >= next_progress - 1e-9:
            next_progress += 10.0
            px, py, _ = sim.physics.pose_mm_deg
            progress(t_new, s.time_limit_s, math.hypot(px - goal[0], py - goal[1]))
        if rec.mode is CycleMode.DONE:
            end = "goal"
            break
        if rec.state is State.FAULT and fault_at is None:
            fault_at = t_new
        if fault_at is not None and t_new - fault_at >= 1.0:
            end = "fault"
            break
    track.last(loop.t_s, sim)
    x, y, _ = sim.physics.pose_mm_deg
    err = math.hypot(x - goal[0], y - goal[1])
    reports = [_finish(rep, call) for rep, call in injected]
    _report_faults(reports, modes, controller)
    return ScenarioResult(
        reached=err <= s.goal_tolerance_mm, final_error_mm=err, collisions=track.collisions,
        min_clearance_mm=track.min_clear, sim_time_s=loop.t_s,
        wall_time_s=time.perf_counter() - wall0, gait_switches=gait_switches(gaits),
        trajectory=track.samples, series=track.series, faults=reports if s.faults else None,
        end=end, end_detail="; ".join(controller.fault_history) if end == "fault" else "",
        plan_duration_s=plan.duration_s)


class _Track:
    """The trajectory samples (JSON), the series (pictures) and the clearance."""

    def __init__(self, clear: Clearance) -> None:
        self.clear = clear
        self.samples: list[Sample] = []
        self.series: list[SeriesPoint] = []
        self.min_clear = math.inf
        self.collisions = 0
        self._next_sample = 0.0
        self._next_series = 0.0

    def _chain(self, t: float, sim: SimRobot) -> None:
        pts = sim.physics.links_xy_mm()
        c = self.clear.of_chain(pts)
        self.min_clear = min(self.min_clear, c)
        self.collisions += int(c < 0.0)
        self.samples.append(Sample(t, sim.physics.pose_mm_deg, pts))

    def sample(self, t: float, sim: SimRobot, rec: CycleRecord, s: RunSettings) -> None:
        if t >= self._next_sample - 1e-9:
            self._next_sample += 1.0 / s.sample_hz
            self._chain(t, sim)
        if t >= self._next_series - 1e-9:
            self._next_series += 1.0 / s.series_hz
            self.series.append(SeriesPoint(t, sim.physics.pose_mm_deg[2],
                                           math.degrees(float(sim.physics.xi[2])), rec.gait,
                                           rec.param, rec.mode.value))

    def last(self, t: float, sim: SimRobot) -> None:
        if not self.samples or self.samples[-1].t_s < t - 1e-9:
            self._chain(t, sim)


def _inject(f: Fault, t: float, drives: SimDriveSet, operator: Any, k: Any
            ) -> tuple[dict[str, Any], _Call | None]:
    rep: dict[str, Any] = {"kind": f.kind, "at_s": round(t, 3)}
    call = None
    if f.kind == "pose_drop":
        rep["duration_s"] = f.value  # the stream drops it (set up before the run)
    elif f.kind == "kill":
        drives.kill(int(f.value))
        rep["node"] = int(f.value)
    elif f.kind == "bad_plan":  # refused by the plan checks: no cycle is involved
        call = _Call(operator, k.plan, MALFORMED_PLAN)
    return rep, call


def _finish(rep: dict[str, Any], call: _Call | None) -> dict[str, Any]:
    if call is not None:
        reply = call.result(m.PlanReply)
        rep["accepted"] = reply.accepted
        rep["reasons"] = [{"field": p.field, "value": p.value, "problem": p.problem}
                          for p in reply.reasons]
    return rep


def _report_faults(reports: list[dict[str, Any]],
                   modes: list[tuple[float, CycleMode, State]], controller: Controller) -> None:
    """What the daemon did after each fault, read from its cycle records."""
    for rep in reports:
        t0 = rep["at_s"]
        after = [(t, mode, state) for t, mode, state in modes if t >= t0]
        if rep["kind"] == "pose_drop":
            held = [t for t, mode, _ in after if mode is CycleMode.NO_POSE]
            rep["held_from_s"] = round(held[0], 3) if held else None
            rep["held_until_s"] = round(held[-1], 3) if held else None
            resumed = [t for t, mode, _ in after
                       if held and t > held[-1] and mode is CycleMode.PLAN]
            rep["resumed_at_s"] = round(resumed[0], 3) if resumed else None
            rep["outcome"] = ("held, then resumed" if held and resumed else
                              "held, not resumed" if held else "not held")
        elif rep["kind"] == "kill":
            faulted = [t for t, _, state in after if state is State.FAULT]
            rep["fault_at_s"] = round(faulted[0], 3) if faulted else None
            rep["faults"] = list(controller.fault_history)
            named = any(f"node {rep['node']}" in x for x in controller.fault_history)
            rep["outcome"] = ("fault reported, naming the node" if faulted and named else
                              "fault reported" if faulted else "no fault")
        elif rep["kind"] == "bad_plan":
            window = [mode for t, mode, _ in after if t <= t0 + 1.0]
            rep["motion_continued"] = bool(window) and all(mode is CycleMode.PLAN
                                                           for mode in window)
            rep["outcome"] = ("rejected, motion continued" if not rep["accepted"]
                              and rep["motion_continued"] else "not as specified")
