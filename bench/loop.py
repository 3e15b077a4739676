"""The daemon's loop: compute time per cycle and its parts, wall-clock jitter, plan upload
round trip (JSON).

One process: 12 simulated drives on a virtual CAN bus, the daemon on Zenoh (loopback),
a pose source. Figures:

- ``daemon_step_without_bus_200hz``: the daemon's own cost — ``Daemon.step`` on ideal joints
  (no CAN, no simulated drives competing for the interpreter);
- ``compute_<rate>hz``: time of one ``Daemon.step`` (read → update → write plus its
  publications), median/p99/max, and of its parts measured in the same run: gait engine,
  Ruckig smoother, CAN read + write;
- ``jitter_100hz``: |period − 10 ms| of the wall-clock loop over ``--jitter-s`` seconds
  (default 60) while the drives run;
- ``upload_round_trip``: request → reply of a plan of 100, 1,000 and 10,000 waypoints.

Run: ``.venv/bin/python bench/loop.py [--jitter-s 60]``.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import threading
import time

# bench/ holds can.py (the CAN bench, named like python-can's package): keep this folder off
# the import path so "import can" finds python-can
_here = os.path.dirname(os.path.abspath(__file__))
sys.path[:] = [p for p in sys.path if os.path.abspath(p or ".") != _here]

import numpy as np  # noqa: E402

from drivers import messages as m  # noqa: E402
from drivers.canbus import CanBusConfig, open_bus  # noqa: E402
from drivers.cia402_master import Cia402Master, MasterConfig  # noqa: E402
from drivers.zenoh_bus import ZenohConfig, declare_publisher, keys, open_session, request  # noqa: E402
from firmware_host.controller import Controller, ControllerConfig  # noqa: E402
from firmware_host.daemon import Daemon  # noqa: E402
from firmware_host.hardware import CanHardware, HardwareState  # noqa: E402
from firmware_host.loop import WallLoop  # noqa: E402
from gaits.table import table_for  # noqa: E402
from sim.drives import SimDriveSet  # noqa: E402
from snakectl.config import REPO_ROOT, load_robot  # noqa: E402
from snakectl.mapfiles import load_gait_maps  # noqa: E402

EDS = REPO_ROOT / "config" / "snake_servo.eds"


def stats_ms(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs) * 1e3
    return {"median_ms": round(float(np.median(a)), 4),
            "p99_ms": round(float(np.percentile(a, 99)), 4),
            "max_ms": round(float(a.max()), 4), "n": int(a.size)}


class Timed:
    """Wraps a method and keeps the time of each call (the parts of a cycle)."""

    def __init__(self, obj: object, name: str) -> None:
        self.times: list[float] = []
        inner = getattr(obj, name)

        def call(*a, **k):
            t0 = time.perf_counter()
            try:
                return inner(*a, **k)
            finally:
                self.times.append(time.perf_counter() - t0)

        setattr(obj, name, call)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def plan_of(n: int, robot_name: str) -> bytes:
    wps = [{"t_s": 5.0 * i, "x_mm": 36.0 * 5 * i, "y_mm": 0.0, "theta_deg": 0.0, "gait": "RL",
            "param": 0.0} for i in range(n)]
    return json.dumps({"version": "snakectl.plan/1", "robot": robot_name,
                       "created": "2026-12-14T00:00:00+00:00", "map": "bench",
                       "waypoints": wps}).encode()


class IdealJoints:
    """Hardware that reaches every target at once: the daemon's own cost, without a bus."""

    def __init__(self, n: int) -> None:
        self.q = np.zeros(n)
        self.enabled = False

    def read(self, t_s: float) -> HardwareState:
        return HardwareState(t_s, self.q.copy(), self.enabled, None)

    def write(self, t_s: float, targets_rad) -> None:
        if targets_rad is not None:
            self.q = np.asarray(targets_rad, dtype=float)

    def enable(self, t_s: float) -> None:
        self.enabled = True

    def disable(self, t_s: float) -> None:
        self.enabled = False

    def quick_stop(self, t_s: float, reason: str) -> None:
        self.enabled = False

    def reset(self, t_s: float) -> None:
        return None


def without_bus(robot, tables, maps, session, rate: float, cycles: int) -> dict[str, object]:
    """Daemon.step on ideal joints, stepped back to back (no CAN, no simulated drives)."""
    controller = Controller(robot, IdealJoints(robot.joint_count), tables, maps,
                            ControllerConfig(rate_hz=rate))
    daemon = Daemon(controller, session, None, time.monotonic, dict).open()
    controller.configure(0.0)
    controller.command("start", 0.0)
    controller.command("gait", 0.0, "rectilinear", 5e-4)
    controller.on_pose((0.0, 0.0, 0.0), 0.0)
    steps = []
    for i in range(cycles):
        t0 = time.perf_counter()
        daemon.step(i / rate)
        steps.append(time.perf_counter() - t0)
    daemon.close()
    return stats_ms(steps[int(rate):])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jitter-s", type=float, default=60.0, help="length of the jitter run (s)")
    ap.add_argument("--compute-s", type=float, default=10.0, help="length of each compute run")
    args = ap.parse_args()
    robot = load_robot()
    tables = {g: table_for(g, robot) for g in ("tip", "rectilinear")}
    maps = load_gait_maps()
    out: dict[str, object] = {}
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    session = open_session(ZenohConfig(robot=robot.name, listen=(endpoint,)))
    client = open_session(ZenohConfig(robot=robot.name, connect=(endpoint,), listen=()))
    k = keys(robot.name)
    stop = threading.Event()

    def poses() -> None:
        pub = declare_publisher(client, k.pose, m.Pose)
        seq = 0
        while not stop.is_set():
            pub.put(m.Pose(t_s=time.monotonic(), x_mm=0.0, y_mm=0.0, theta_deg=0.0, seq=seq))
            seq += 1
            time.sleep(0.01)

    threading.Thread(target=poses, daemon=True).start()
    out["daemon_step_without_bus_200hz"] = without_bus(robot, tables, maps, session, 200.0,
                                                       4000)
    runs = [(100.0, args.compute_s, "compute_100hz"), (200.0, args.compute_s, "compute_200hz"),
            (100.0, args.jitter_s, "jitter_100hz")]
    for n_run, (rate, seconds, name) in enumerate(runs):
        can_cfg = CanBusConfig("virtual", f"bench-loop-{n_run}")
        drives = SimDriveSet(open_bus(can_cfg), robot, EDS).start().run()
        master = Cia402Master(open_bus(can_cfg), robot, EDS,
                              MasterConfig(rate_hz=rate, heartbeat_timeout_s=0.3))
        master.bring_up()
        controller = Controller(robot, CanHardware(master), tables, maps,
                                ControllerConfig(rate_hz=rate))
        loop = WallLoop(rate)
        daemon = Daemon(controller, session, None, time.monotonic, loop.stats.summary).open()
        parts = {"gait_engine": Timed(controller.engine, "update"),
                 "ruckig": Timed(controller.smoother, "step"),
                 "can_read": Timed(master, "read"), "can_write": Timed(master, "write")}
        steps: list[float] = []

        def step(t: float, daemon=daemon, steps=steps) -> None:
            t0 = time.perf_counter()
            daemon.step(t)
            steps.append(time.perf_counter() - t0)

        controller.configure(time.monotonic())
        controller.command("start", time.monotonic())
        controller.command("gait", time.monotonic(), "rectilinear", 5e-4)
        if name == "jitter_100hz":
            for size in (100, 1000, 10000):  # uploads while the loop is not yet running
                payload = plan_of(size, robot.name)
                rts = []
                for _ in range(5 if size < 10000 else 3):
                    t0 = time.perf_counter()
                    reply = m.decode(request(client, k.plan, payload, 10.0), m.PlanReply)
                    rts.append(time.perf_counter() - t0)
                    assert reply.accepted, reply
                out[f"upload_round_trip_{size}_waypoints"] = {
                    "median_ms": round(float(np.median(rts)) * 1e3, 3),
                    "bytes": len(payload)}
        stats = loop.run(step, duration_s=seconds)
        summary = stats.summary()
        if name.startswith("compute"):
            out[name] = {"cycle": stats_ms(steps[int(rate):]),
                         **{p: stats_ms(t.times[int(rate):]) for p, t in parts.items()},
                         "overruns": summary["overruns"], "state": controller.state.value}
        else:
            out[name] = {k2: round(v, 4) if isinstance(v, float) else v
                         for k2, v in summary.items() if k2.startswith(("jitter", "period",
                                                                          "overruns", "cycles"))}
            out[name]["state"] = controller.state.value
        daemon.close()
        master.shutdown()
        master.close()
        drives.close()
    stop.set()
    client.close()
    session.close()
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
