"""The daemon against the simulated drives on a virtual CAN bus, with Zenoh on loopback.

One process, the wall clock at 100 Hz: the daemon's loop runs on a thread, the simulated
drives on theirs, the test plays the pose source and the operator over Zenoh. The checks
are contracts: states, replies, limits of every commanded target, what the log holds.
"""

from __future__ import annotations

import itertools
import json
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from drivers import messages as m
from drivers.canbus import BusConfig as CanConfig
from drivers.canbus import open_bus
from drivers.cia402_master import Cia402Master, MasterConfig
from drivers.recorder import Recorder, RecorderThread, read_log
from drivers.zenoh_bus import BusConfig, declare_publisher, keys, open_session, request
from firmware_host.controller import Controller, ControllerConfig
from firmware_host.daemon import Daemon
from firmware_host.hardware import CanHardware
from firmware_host.loop import WallLoop
from gaits.table import table_for
from sim.drives import SimDriveSet
from snakectl.config import REPO_ROOT
from snakectl.mapfiles import load_gait_maps

EDS = REPO_ROOT / "config" / "snake_servo.eds"
RATE = 100.0
_channels = itertools.count()


def plan_json(robot_name: str, **overrides) -> bytes:
    """A small hand-made plan: crawl 10 s, turn in place one cycle, crawl again."""
    wps = [
        {"t_s": 0.0, "x_mm": 0.0, "y_mm": 0.0, "theta_deg": 0.0, "gait": "RL", "param": 0.0},
        {"t_s": 10.0, "x_mm": 360.0, "y_mm": 0.0, "theta_deg": 0.0, "gait": "RL", "param": 0.0},
        {"t_s": 15.0, "x_mm": 380.0, "y_mm": 0.0, "theta_deg": 20.0, "gait": "TiP",
         "param": 100.0},
        {"t_s": 25.0, "x_mm": 720.0, "y_mm": 120.0, "theta_deg": 20.0, "gait": "RL",
         "param": 0.0},
    ]
    plan = {"version": "snakectl.plan/1", "robot": robot_name,
            "created": "2026-12-14T00:00:00+00:00", "map": "test", "waypoints": wps}
    plan.update(overrides)
    return json.dumps(plan).encode()


class Rig:
    """Drives, master, controller, daemon, loop thread, and a pose source."""

    def __init__(self, robot, endpoint: str, log: Path) -> None:
        self.robot = robot
        can_cfg = CanConfig("virtual", f"daemon-test-{next(_channels)}")
        self.drives = SimDriveSet(open_bus(can_cfg), robot, EDS).start().run()
        # generous heartbeats: the drives, the daemon and Zenoh share two cores with the test
        self.master = Cia402Master(open_bus(can_cfg), robot, EDS,
                                   MasterConfig(rate_hz=RATE, heartbeat_period_s=0.2,
                                                heartbeat_timeout_s=0.6,
                                                drive_consumer_timeout_s=0.5))
        self.master.bring_up()
        tables = {g: table_for(g, robot) for g in ("tip", "rectilinear")}
        self.controller = Controller(robot, CanHardware(self.master), tables, load_gait_maps(),
                                     ControllerConfig(rate_hz=RATE, pose_timeout_s=0.3))
        self.session = open_session(BusConfig(robot=robot.name, listen=(endpoint,)))
        self.client = open_session(BusConfig(robot=robot.name, connect=(endpoint,), listen=()))
        self.recorder = RecorderThread(Recorder(log, fsync=False))
        self.loop = WallLoop(RATE)
        self.daemon = Daemon(self.controller, self.session, self.recorder, time.monotonic,
                             self.loop.stats.summary).open()
        self.records = []
        self.controller.configure(time.monotonic())
        self.keys = keys(robot.name)
        self._thread = threading.Thread(target=self.loop.run, args=(self._step,), daemon=True)
        self._thread.start()
        self.pose = [0.0, 0.0, 0.0]
        self.pose_on = threading.Event()
        self.pose_on.set()
        self._pose_stop = threading.Event()
        self.poses_sent = 0
        self._pose_thread = threading.Thread(target=self._publish_poses, daemon=True)
        self._pose_thread.start()

    def _step(self, t: float) -> None:
        self.records.append(self.daemon.step(t))

    def _publish_poses(self) -> None:
        pub = declare_publisher(self.client, self.keys.pose, m.Pose)
        seq = 0
        while not self._pose_stop.is_set():
            if self.pose_on.is_set():
                x, y, th = self.pose
                pub.put(m.Pose(t_s=time.monotonic(), x_mm=x, y_mm=y, theta_deg=th, seq=seq))
                seq += 1
                self.poses_sent += 1
            time.sleep(0.02)
        pub.close()

    def cmd(self, cmd: str, **kw) -> m.CommandReply:
        payload = m.encode(m.Command(cmd=cmd, **kw))
        return m.decode(request(self.client, self.keys.cmd, payload, 3.0), m.CommandReply)

    def upload(self, payload: bytes) -> m.PlanReply:
        return m.decode(request(self.client, self.keys.plan, payload, 3.0), m.PlanReply)

    def wait(self, what, timeout_s: float = 5.0) -> None:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            if what():
                return
            time.sleep(0.02)
        raise AssertionError(f"timed out waiting for {what}")

    def close(self) -> None:
        self._pose_stop.set()
        self.loop.stop.set()
        self._thread.join(5)
        self._pose_thread.join(5)
        self.daemon.close()
        self.master.close()
        self.drives.close()
        self.client.close()
        self.session.close()
        self.recorder.close()


@pytest.fixture
def rig(robot, endpoint, tmp_path):
    r = Rig(robot, endpoint, tmp_path / "run.mcap")
    yield r
    r.close()


def check_limits(robot, records) -> None:
    """Every commanded target within position, velocity, acceleration and jerk limits."""
    q = np.array([r.targets_rad for r in records if r.state == "active"])
    dt = 1.0 / RATE
    assert np.all(np.abs(q) <= robot.position_limits_rad + 1e-9)
    v = np.diff(q, axis=0) / dt
    a = np.diff(v, axis=0) / dt
    j = np.diff(a, axis=0) / dt
    assert np.all(np.abs(v) <= robot.velocity_limits_rad_s * (1 + 1e-6))
    assert np.all(np.abs(a) <= robot.acceleration_limits_rad_s2 + robot.jerk_limits_rad_s3 * dt)
    assert np.all(np.abs(j) <= 2 * robot.jerk_limits_rad_s3 * (1 + 1e-6))


def test_bring_up_plan_upload_motion_within_limits(rig, robot, tmp_path):
    assert rig.controller.state.value == "inactive"
    reply = rig.upload(plan_json(robot.name))
    assert reply.accepted and reply.waypoints == 4 and reply.plan_id == "1"
    assert rig.cmd("start").ok
    rig.wait(lambda: rig.records and rig.records[-1].mode == "plan")
    time.sleep(3.0)
    moving = [r for r in rig.records if r.mode == "plan"]
    assert {r.gait for r in moving} == {"rectilinear"}  # the first stretch is a crawl
    actual = np.array([r.actual_rad for r in moving])
    assert np.ptp(actual, axis=0).max() > 0.3  # the drives really moved
    np.testing.assert_allclose(rig.drives.positions_rad(), actual[-1], atol=0.3)
    # a malformed plan is rejected with every reason; the motion goes on undisturbed
    bad = plan_json(robot.name, version="snakectl.plan/0", map=7)
    n_before = len(rig.records)
    reply = rig.upload(bad)
    assert not reply.accepted
    fields = {p.field for p in reply.reasons}
    assert {"version", "map"} <= fields
    time.sleep(0.5)
    after = rig.records[n_before:]
    assert all(r.mode == "plan" and r.plan_id == 1 for r in after)
    check_limits(robot, rig.records)


def test_a_thousand_malformed_uploads_leave_the_daemon_running(rig, robot):
    assert rig.cmd("gait", gait="tip", param=60.0).ok is False  # inactive: refused
    assert rig.cmd("start").ok
    assert rig.cmd("gait", gait="tip", param=60.0).ok
    rng = np.random.default_rng(5)
    good = json.loads(plan_json(robot.name))
    for i in range(1000):
        bad = json.loads(json.dumps(good))
        wp = bad["waypoints"][int(rng.integers(0, 4))]
        choice = i % 5
        if choice == 0:
            wp["param"] = 1e3  # past the limit
        elif choice == 1:
            wp["gait"] = "slither"
        elif choice == 2:
            wp["t_s"] = -5.0 if wp["t_s"] else float("nan")
        elif choice == 3:
            bad.pop("waypoints")
        payload = json.dumps(bad).encode() if choice != 4 else b"{not json" + bytes([i % 256])
        reply = rig.upload(payload)
        assert not reply.accepted and reply.reasons
    cycles = len(rig.records)
    time.sleep(0.3)
    assert len(rig.records) > cycles  # still cycling
    assert rig.controller.rejected_plans == 1000
    assert rig.controller.state.value == "active"
    assert rig.records[-1].gait == "tip"
    check_limits(robot, rig.records)


def test_lost_pose_holds_the_joints_and_returns(rig, robot):
    assert rig.upload(plan_json(robot.name)).accepted
    assert rig.cmd("start").ok
    rig.wait(lambda: rig.records and rig.records[-1].mode == "plan")
    time.sleep(1.0)
    rig.pose_on.clear()
    rig.wait(lambda: rig.records[-1].mode == "no_pose", 2.0)
    t_lost = rig.records[-1].t_s
    time.sleep(1.0)
    held = [r for r in rig.records if r.mode == "no_pose"]
    q = np.array([r.targets_rad for r in held])
    assert np.abs(np.diff(q[-20:], axis=0)).max() < 1e-9  # at rest, held
    phases = {round(r.phase, 9) for r in held}
    assert len(phases) == 1  # the gait is frozen where it was
    rig.pose_on.set()
    rig.wait(lambda: rig.records[-1].mode == "plan", 2.0)
    assert rig.records[-1].t_s > t_lost
    check_limits(robot, rig.records)


def test_drive_lost_faults_quick_stops_and_reports(rig, robot):
    assert rig.cmd("start").ok
    assert rig.cmd("gait", gait="rectilinear", param=0.0).ok
    time.sleep(1.0)
    rig.drives.kill(5)
    rig.wait(lambda: rig.controller.state.value == "fault", 2.0)
    assert any("node 5" in f for f in rig.controller.faults)
    status = rig.daemon.status(time.monotonic())
    assert status.state == "fault" and any("node 5" in f for f in status.faults)
    # the others were quick-stopped: none of them in operation enabled any more
    rig.wait(lambda: all(s.name != "OPERATION_ENABLED" for nid, s in rig.drives.states().items()
                         if nid != 5), 2.0)
    reply = rig.cmd("start")
    assert not reply.ok and "fault" in reply.error


def test_estop_quick_stops_within_a_cycle(rig, robot):
    assert rig.cmd("start").ok
    assert rig.cmd("gait", gait="tip", param=-80.0).ok
    time.sleep(1.0)
    reply = rig.cmd("estop")
    assert reply.ok and reply.state == "estop"
    # the master was told before the reply went out: the very next cycle's RPDOs carry the
    # quick-stop controlword to every drive
    assert rig.master.state == "fault"
    n = len(rig.records)
    rig.wait(lambda: len(rig.records) >= n + 2, 2.0)
    rig.wait(lambda: all(s.name in ("QUICK_STOP_ACTIVE", "SWITCH_ON_DISABLED")
                         for s in rig.drives.states().values()), 1.0)
    assert rig.cmd("gait", gait="tip", param=10.0).ok is False
    reset = rig.cmd("reset")
    assert reset.ok and reset.state == "inactive"


def test_the_log_reads_back_with_schemas_and_counts(robot, endpoint, tmp_path):
    log = tmp_path / "run.mcap"
    rig = Rig(robot, endpoint, log)
    try:
        assert rig.upload(plan_json(robot.name)).accepted
        assert rig.cmd("start").ok
        assert not rig.upload(b"[]").accepted
        time.sleep(1.5)
    finally:
        rig.close()
    contents = read_log(log)
    assert contents.complete
    counts = contents.counts()
    for ch in contents.channels.values():
        assert ch.schema_id in contents.schemas  # every channel has a schema
    assert counts["/joints"] == len(rig.records)
    assert counts["/plan"] == 2 and counts["/plan/reply"] == 2
    assert counts["/cmd"] == 1 and counts["/cmd/reply"] == 1
    assert counts["/foxglove/plan"] == 1
    assert counts["/status"] >= 10 and counts["/foxglove/body"] >= 10
    assert 0 < counts["/pose"] <= rig.poses_sent
    assert counts["/foxglove/pose"] == counts["/pose"]
    first = contents.decoded("/joints")[0]
    assert len(first["target_rad"]) == 12 and math.isfinite(first["t_s"])


def test_random_gait_switches_stay_within_limits(rig, robot):
    """Direct gait commands at random times, gaits and parameters: the targets sent to the
    drives never leave the joint limits, whatever the engine and the blends ask for."""
    assert rig.cmd("start").ok
    rng = np.random.default_rng(17)
    end = time.monotonic() + 9.0
    while time.monotonic() < end:
        if rng.uniform() < 0.5:
            reply = rig.cmd("gait", gait="tip", param=float(rng.uniform(-120, 120)))
        else:
            reply = rig.cmd("gait", gait="rectilinear", param=float(rng.uniform(-1.5e-3, 1.5e-3)))
        assert reply.ok, reply.error
        time.sleep(float(rng.uniform(0.2, 2.0)))
    gaits = {r.gait for r in rig.records if r.mode == "direct"}
    assert gaits == {"tip", "rectilinear"}
    assert rig.controller.state.value == "active"
    check_limits(robot, rig.records)
