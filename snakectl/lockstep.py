"""The lockstep harness: the daemon and the simulated robot in one process on one simulated
clock, stepped together, cycle by cycle.

It lives at the edge (``snakectl/``) because it imports both sides: the daemon built by
:class:`firmware_host.assembly.DaemonAssembly` (the one assembly ``snakectl run`` uses,
with the same configuration defaults) and the simulated robot built by
:class:`sim.assembly.SimRobotAssembly`. It meets them only at public methods: which nodes
answered SYNC n (:meth:`Cia402Master.answered`), which nodes answered it at once
(:meth:`SimDriveSet.answered_last_sync`), how many poses the daemon has received
(:attr:`Daemon.poses_received`), whether a request waits for the next cycle
(:attr:`Daemon.waiting_requests`). The scenario runner (:mod:`snakectl.scenario`) and the
daemon's tests use it.

Each :meth:`LockstepRig.cycle`:

1. the clock is set to ``t``; the daemon steps (reads the TPDOs of the last SYNC, takes what
   arrived, tracks, writes RPDOs and SYNC);
2. the rig waits until every answering drive's TPDO for that SYNC has reached the master,
   runs the drives' timers, moves the body one period by the positions the drives reached,
   and publishes the poses due; it waits until the daemon has received them.

An operator's request (:meth:`call`) runs on a thread of its own, because the daemon answers
it from a cycle: :meth:`await_request` waits (wall time, bounded) until the daemon holds it,
so the cycle that takes it is the next one whatever the machine's speed, and a run is the
same twice. Nothing else waits on wall time.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TypeVar

from drivers import messages as m
from drivers.canbus import CanBusConfig, open_bus
from drivers.clock import SimClock
from drivers.foxglove_live import LiveView
from drivers.loopback import free_endpoint
from drivers.run_log import RunLog
from drivers.zenoh_bus import declare_publisher, request
from drivers.zenoh_config import ZenohConfig, keys, open_session
from firmware_host.assembly import DaemonAssembly, DaemonHandles
from firmware_host.config import DaemonConfig, daemon_config
from firmware_host.controller import Controller
from firmware_host.cycle import CycleRecord
from firmware_host.daemon import Daemon, DaemonSettings
from firmware_host.loop import SimulatedLoop
from gaits.maps import GaitMaps
from gaits.names import Gait
from gaits.robot import Robot
from gaits.table import JointTable
from sim.assembly import SimRobotAssembly, SimRobotConfig
from sim.robot import LockstepError, SimRobot
from sim.world import BodyWorld
from snakectl.config import REPO_ROOT
from snakectl.logmeta import log_metadata

M = TypeVar("M", bound=m.Message)
_channels = itertools.count()


def rig_daemon_config() -> DaemonConfig:
    """The daemon's configuration in the rig: the defaults of ``snakectl run`` but for the
    rate (100 Hz), the CAN interface (``lockstep``), ``realtime`` off and plan checking on
    a thread (no process start per run; no deadline to miss). Change it with
    :meth:`DaemonConfig.replace` (checked as the file is)."""
    return daemon_config({"daemon": {"rate_hz": 100.0, "realtime": False,
                                     "plan_check": "thread"},
                          "can": {"interface": "lockstep"}}, Path.cwd(), REPO_ROOT)


@dataclass(frozen=True)
class RigSettings:
    """What differs between lockstep runs: the simulated robot's settings (``robot``: start,
    pose stream, seed, body steps, world), the daemon's configuration (``daemon``: rate,
    pose timeout, log file, CAN interface, any other key of its file; the rig sets the CAN
    channel and the EDS), and how the two meet.

    ``daemon.can_interface`` is ``lockstep`` (frames delivered before ``send`` returns) or
    ``virtual`` (python-can's queues and threads); ``pose_session`` ``shared`` publishes
    the poses on the daemon's own session (delivered before the put returns) or ``own``
    on a session of its own over TCP loopback. ``router``: a Zenoh router's endpoint
    (``snakectl router``) that the daemon's session, the pose session and the operator
    connect to as clients, as a fleet's robots do (peers that listen nowhere would not
    reach each other through it: zenoh's peers mesh directly); None: the daemon's session
    listens on a fresh loopback port and the others connect to it as peers.
    """

    robot: SimRobotConfig = field(default_factory=SimRobotConfig)
    daemon: DaemonConfig = field(default_factory=rig_daemon_config)
    pose_session: str = "shared"
    #: serve the log's channels live over the Foxglove WebSocket protocol on this port of
    #: 127.0.0.1 (0: a free one, see ``LockstepRig.live.port``); None: no live view
    foxglove_port: int | None = None
    #: the log's ``scenario`` metadata record (map, start, goal, seed, ...)
    log_metadata: tuple[tuple[str, str], ...] = ()
    lockstep_timeout_s: float = 5.0
    router: str | None = None

    def __post_init__(self) -> None:
        if self.pose_session not in ("shared", "own"):
            raise ValueError(f"pose_session = {self.pose_session!r}: must be shared or own")
        if self.daemon.can_interface not in ("lockstep", "virtual"):
            raise ValueError(f"daemon.can_interface = {self.daemon.can_interface!r}: the rig "
                             "runs on lockstep or virtual")


class Call:
    """A Zenoh request on a thread of its own (the daemon answers it from a cycle)."""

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

    def wait(self, timeout_s: float) -> bool:
        """Wait up to ``timeout_s`` for the reply; whether it came."""
        self._thread.join(timeout_s)
        return self.done

    def result(self, type_: type[M], timeout_s: float = 10.0) -> M:
        self._thread.join(timeout_s)
        if self.error is not None:
            raise LockstepError(f"the request failed: {self.error}")
        if self.reply is None:
            raise LockstepError(f"no reply within {timeout_s} s")
        return m.decode(self.reply, type_)


class LockstepRig:
    """Daemon and simulated robot in lockstep (see the module doc); a context manager.

    Attributes after entering: ``daemon``, ``controller``, ``master``, ``sim`` (the
    :class:`SimRobot`), ``drives``, ``clock``, ``loop``, ``operator`` (a client session),
    ``keys``, ``endpoint`` (the daemon's session listens there).
    """

    def __init__(self, robot: Robot, tables: Mapping[Gait, JointTable], maps: GaitMaps,
                 eds: str | os.PathLike[str], settings: RigSettings | None = None,
                 physics: BodyWorld | None = None) -> None:
        self.robot = robot
        #: the body when a world of several robots holds it (None: the rig builds it from
        #: ``settings.robot.world``); such a rig is stepped by
        #: :class:`snakectl.fleet_lockstep.FleetLockstep`
        self.shared_body = physics
        self.settings = settings or RigSettings()
        self.tables, self.maps, self.eds = tables, maps, eds
        #: the control rate: the daemon's, else the robot description's
        self.rate_hz = self.settings.daemon.rate_hz or robot.control_rate_hz
        self.clock = SimClock()
        self.loop = SimulatedLoop(self.rate_hz)
        self.keys = keys(robot.name)
        self.rec: CycleRecord | None = None
        self._stack = contextlib.ExitStack()

    def __enter__(self) -> LockstepRig:
        try:
            self._build()
        except BaseException:
            self._stack.close()
            raise
        return self

    def _build(self) -> None:
        s, st, name = self.settings, self._stack, self.robot.name
        channel = f"lockstep-{os.getpid()}-{next(_channels)}"
        can_cfg = CanBusConfig(s.daemon.can_interface, channel)
        if s.router is None:
            endpoint = free_endpoint()
            own = ZenohConfig(robot=name, listen=(endpoint,))
        else:  # a fleet's robot: every session a client of the router (module doc)
            endpoint = s.router
            own = ZenohConfig(robot=name, mode="client", connect=(endpoint,), listen=())
        self.endpoint = endpoint  # where other sessions connect to the daemon
        session = open_session(own)
        st.callback(session.close)
        client = ZenohConfig(robot=name, mode="peer" if s.router is None else "client",
                             connect=(endpoint,), listen=())
        robot_session = open_session(client) if s.pose_session == "own" else None
        if robot_session is not None:
            st.callback(robot_session.close)
        self.operator = open_session(client)
        st.callback(self.operator.close)
        # The daemon's log, written on the loop's thread (drivers.run_log: no deadline to
        # miss here), flushed every 0.5 s of log time, without fsync: a killed run keeps what
        # was flushed. Log time is wall time: simulated time 0 is logged at the moment the
        # rig was built.
        config = replace(s.daemon, can_channel=channel, eds=Path(self.eds))
        log = st.enter_context(RunLog(
            config.record, live_port=s.foxglove_port, live_name=f"snakectl {name} (simulated)",
            metadata=lambda wall: log_metadata(self.robot, config, simulated=True,
                                               start_wall_ns=wall,
                                               scenario=dict(s.log_metadata) or None),
            clock=self.clock, threaded=False, fsync=False))
        self.live: LiveView | None = log.live
        recorder = log.recorder
        pose_pub = declare_publisher(robot_session or session, self.keys.pose, m.Pose)
        st.callback(pose_pub.close)
        sim = st.enter_context(SimRobotAssembly(
            self.robot, open_bus(can_cfg), self.eds, pose_pub.put, s.robot, clock=self.clock,
            physics=self.shared_body))
        self.sim: SimRobot = sim.robot
        self.drives = sim.drives
        asm = st.enter_context(DaemonAssembly(
            self.robot, config, self.tables, self.maps,
            DaemonHandles(open_can=lambda: open_bus(can_cfg), session=session,
                          clock=self.clock, sleep=self.clock.sleep, recorder=recorder,
                          loop_stats=self.loop.stats.summary),
            settings=DaemonSettings(pose_direct=s.pose_session == "shared")))
        assert asm.daemon is not None and asm.master is not None and asm.controller
        self.assembly = asm
        self.daemon: Daemon = asm.daemon
        self.controller: Controller = asm.controller
        self.master = asm.master
        if not pose_pub.wait_matched(5.0):
            raise LockstepError("the daemon's pose subscriber was not seen within 5 s")

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        self._stack.close()

    # ------------------------------------------------------------------ stepping
    def publish_first_pose(self) -> None:
        """The first pose before anything moves, as a motion-capture system gives it."""
        before, got = self.sim.published, self.daemon.poses_received
        self.sim.publish_due()
        self._wait_poses(got + self.sim.published - before)

    def _wait_poses(self, count: int) -> None:
        timeout = self.settings.lockstep_timeout_s
        deadline = time.monotonic() + timeout
        while self.daemon.poses_received < count:
            if time.monotonic() > deadline:
                raise LockstepError(f"the daemon had {self.daemon.poses_received} poses, "
                                    f"not {count}, after {timeout} s")
            time.sleep(2e-5)

    def _cycle(self, t: float) -> None:
        self.clock.set(t)
        self.rec = self.daemon.step(t)

    def _between(self, t: float, h: float) -> None:
        due = self.drives_after(t, h)
        if due is not None:
            self.sim.physics.step(due, self.sim.drives.positions_rad())
            self.sim.body_moved()
        self.poses_at(t + h)

    def drives_after(self, t: float, h: float) -> float | None:
        """After the daemon's step at ``t`` (module doc, 2): wait for the drives' answers,
        the clock to ``t + h``, the drives' timers; the body's step due (None: not now)."""
        self.sim.wait_answered(self.master.sync_count, self.master.answered,
                               self.settings.lockstep_timeout_s)
        self.clock.set(t + h)
        return self.sim.tick(t, h)

    def poses_at(self, t: float) -> None:
        """After the body's step: the poses due at ``t`` published and received."""
        before, got = self.sim.published, self.daemon.poses_received
        self.sim.publish_at(t)
        if self.sim.published > before:
            self._wait_poses(got + self.sim.published - before)

    def step_daemon(self) -> tuple[float, float]:
        """The daemon's half of a cycle (module doc, 1) at the loop's time: (that time, the
        period). A world of several robots
        (:class:`snakectl.fleet_lockstep.FleetLockstep`) steps every robot's
        daemon, then :meth:`drives_after`, the bodies together, :meth:`poses_at`."""
        t = self.loop.t_s
        self.loop.run(self._cycle, self.loop.period_s)
        return t, self.loop.period_s

    def cycle(self, periods: int = 1) -> CycleRecord:
        """One control cycle of daemon and robot (module doc). ``periods`` > 1: the next
        cycle comes that many periods after this one, late, as a starved wall-clock loop's
        does (:class:`~firmware_host.loop.WallLoop` skips the deadlines it missed): the
        drives see this cycle's one SYNC, while the drives' timers, the body, the poses and
        the daemon's clock move on by the time that passes."""
        if periods < 1:
            raise ValueError(f"periods = {periods!r}: a cycle comes at least a period after "
                             "the last")
        if periods == 1:
            self.loop.run(self._cycle, self.loop.period_s, self._between)
        else:
            t, h = self.loop.t_s, periods * self.loop.period_s
            self._cycle(t)
            self._between(t, h)
            self.loop.t_s = t + h
        assert self.rec is not None
        return self.rec

    def run(self, seconds: float) -> list[CycleRecord]:
        """Cycles for ``seconds`` of simulated time; their records."""
        return [self.cycle() for _ in range(round(seconds * self.rate_hz))]

    # ------------------------------------------------------------------ requests
    def call(self, key: str, payload: bytes, timeout_s: float = 10.0) -> Call:
        return Call(self.operator, key, payload, timeout_s)

    def await_request(self, call: Call) -> None:
        """Wait (wall time) until the daemon holds ``call``'s request for the next cycle,
        or the call was answered without one (a plan refused by its checks)."""
        timeout = self.settings.lockstep_timeout_s
        deadline = time.monotonic() + timeout
        while self.daemon.waiting_requests == 0 and not call.done:
            if time.monotonic() > deadline:
                raise LockstepError(f"the daemon did not take a request within {timeout} s")
            time.sleep(1e-4)

    def ask(self, key: str, payload: bytes, type_: type[M], max_cycles: int = 1000) -> M:
        """Send a request and step cycles until it is answered (at most ``max_cycles``)."""
        call = self.call(key, payload)
        self.await_request(call)
        for _ in range(max_cycles):
            if call.done:
                break
            self.cycle()
            if self.daemon.waiting_requests == 0 and self.daemon.unanswered_requests == 0:
                # answered by this cycle: the reply is on the daemon's reply thread; waiting
                # for it here (not a fixed slice of wall time) keeps the run the same
                call.wait(self.settings.lockstep_timeout_s)
        return call.result(type_, self.settings.lockstep_timeout_s)

    def command(self, cmd: m.CommandName, **kw: Any) -> m.CommandReply:
        return self.ask(self.keys.cmd, m.encode(m.Command(cmd=cmd, **kw)), m.CommandReply)

    def upload(self, payload: bytes) -> m.PlanReply:
        return self.ask(self.keys.plan, payload, m.PlanReply)

