"""``snakectl scenario --realtime``: daemon, simulated robot and CAN bus in their own
processes, on the wall clock; this process plans, uploads and watches.

Processes: ``snakectl can serve`` (the CAN bus between processes: python-can-remote), ``snakectl
sim robot`` (drives, body, pose stream; it writes its true trajectory as JSON lines) and
``snakectl run`` (the daemon, configured by a generated TOML file exactly as on the robot but
for the CAN interface). The run ends when the daemon's status says the plan is done (last
waypoint, no gait), on a fault, or at the time limit (wall seconds); then every process is
sent SIGTERM and the result is computed from the robot's trajectory file. ``sim_time_s`` is
then the robot process's own time, from its start (before the daemon is up and the plan
starts) to its last sample; the time limit counts wall seconds from ``start``.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from drivers import messages as m
from drivers.zenoh_bus import ZenohConfig, is_alive, keys, open_session, request, subscribe
from sim.scenario import Clearance, Sample, ScenarioResult, SeriesPoint
from snakectl.config import REPO_ROOT
from snakectl.scenario import free_endpoint, gait_switches

SNAKECTL = [sys.executable, "-m", "snakectl"]


def _port() -> int:
    return int(free_endpoint().rsplit(":", 1)[1])


def run_realtime(robot: Any, grid: Any, plan: Any, payload: bytes, goal: tuple[float, float],
                 settings: Any, args: Any = None) -> ScenarioResult:
    """Run the plan with every part in its own process (see the module doc)."""
    wall0 = time.perf_counter()
    s = settings
    tmp = Path(tempfile.mkdtemp(prefix="snakectl-scenario-"))
    can_port, zport = _port(), _port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    name = robot.name
    traj_file = tmp / "robot.jsonl"
    cfg = tmp / "daemon.toml"
    record = f'record = "{s.record}"' if s.record is not None else ""
    cfg.write_text(f"""
[daemon]
rate_hz = {s.rate_hz}
pose_timeout_s = {s.pose_timeout_s}
maps = "{REPO_ROOT / 'maps' / 'articulated.json'}"
{record}
realtime = false

[can]
interface = "remote"
channel = "ws://127.0.0.1:{can_port}/"
eds = "{REPO_ROOT / 'config' / 'snake_servo.eds'}"
heartbeat_timeout_s = 0.3

[bus]
listen = ["{endpoint}"]
""", encoding="utf-8")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    robot_args = ["--robot", args.robot] if args is not None and args.robot else []
    procs: list[subprocess.Popen[str]] = []
    logs = []
    w0 = plan.waypoints[0]
    try:
        server = subprocess.Popen([*SNAKECTL, "can", "serve", "--port", str(can_port)],
                                  stdout=subprocess.PIPE, text=True, env=env)
        procs.append(server)
        server.stdout.readline()  # type: ignore[union-attr]
        rlog = open(tmp / "robot.log", "w", encoding="utf-8")
        logs.append(rlog)
        sim = subprocess.Popen(
            [*SNAKECTL, *robot_args, "sim", "robot", "-i", "remote", "-c",
             f"ws://127.0.0.1:{can_port}/", f"--start={w0.x_mm},{w0.y_mm},{w0.theta_deg}",
             "--connect", endpoint, "--trajectory", str(traj_file), "--seed", str(s.seed),
             "--pose-rate", str(s.pose.rate_hz), "--pose-latency", str(s.pose.latency_s),
             "--pose-noise", str(s.pose.noise_mm)],
            stdout=rlog, stderr=subprocess.STDOUT, text=True, env=env)
        procs.append(sim)
        dlog = open(tmp / "daemon.log", "w", encoding="utf-8")
        logs.append(dlog)
        daemon = subprocess.Popen([*SNAKECTL, *robot_args, "run", "--config", str(cfg)],
                                  stdout=dlog, stderr=subprocess.STDOUT, text=True, env=env)
        procs.append(daemon)
        operator = open_session(ZenohConfig(robot=name, connect=(endpoint,), listen=()))
        try:
            statuses: list[m.Status] = []
            lock = threading.Lock()

            def on_status(st: m.Status) -> None:
                with lock:
                    statuses.append(st)

            sub = subscribe(operator, keys(name).status, m.Status, on_status)
            deadline = time.monotonic() + 120.0
            while not is_alive(operator, name, 1.0):
                if time.monotonic() > deadline or daemon.poll() is not None:
                    raise RuntimeError("the daemon did not come up; its log: "
                                       + (tmp / "daemon.log").read_text()[-2000:])
                time.sleep(0.2)
            reply = m.decode(request(operator, keys(name).plan, payload, 10.0), m.PlanReply)
            if not reply.accepted:
                raise RuntimeError(f"the daemon rejected the plan: {reply.reasons}")
            start_t = time.monotonic()
            cmd = m.decode(request(operator, keys(name).cmd,
                                   m.encode(m.Command(cmd="start")), 10.0), m.CommandReply)
            if not cmd.ok:
                raise RuntimeError(f"the daemon refused start: {cmd.error}")
            last = len(plan.waypoints) - 1
            end = "time_limit"
            detail = ""
            while time.monotonic() - start_t < s.time_limit_s:
                time.sleep(0.2)
                with lock:
                    st = statuses[-1] if statuses else None
                if st is None:
                    continue
                if st.state == "fault":
                    end, detail = "fault", "; ".join(st.faults)
                    break
                if st.plan_id == reply.plan_id and st.waypoint == last and st.gait is None:
                    end = "goal"
                    break
            sub.close()
        finally:
            operator.close()
    finally:
        for p in reversed(procs):
            if p.poll() is None:
                p.terminate()
        for p in reversed(procs):
            try:
                p.wait(15)
            except subprocess.TimeoutExpired:
                p.kill()
        for f in logs:
            f.close()
    samples = [Sample(d["t_s"], tuple(d["pose"]), np.array(d["links_xy_mm"]))
               for d in map(json.loads, traj_file.read_text().splitlines())]
    if not samples:
        raise RuntimeError("the simulated robot wrote no trajectory; its log: "
                           + (tmp / "robot.log").read_text()[-2000:])
    clear = Clearance(grid.blocked, grid.resolution_mm, grid.origin_mm,
                      0.5 * robot.body_width_mm)
    cs = [clear.of_chain(x.links_xy_mm) for x in samples]
    x, y, _ = samples[-1].pose
    err = math.hypot(x - goal[0], y - goal[1])
    with_gait = [(st.gait, "plan" if st.plan_id else "idle") for st in statuses]
    th = np.unwrap(np.radians([x.pose[2] for x in samples]))
    t = np.array([x.t_s for x in samples])
    om = np.degrees(np.gradient(th, t)) if len(t) > 1 else np.zeros(len(t))
    series = [SeriesPoint(float(a), float(b), float(c), None, 0.0, "")
              for a, b, c in zip(t, np.degrees(th), om, strict=True)]
    return ScenarioResult(
        reached=err <= s.goal_tolerance_mm, final_error_mm=err,
        collisions=sum(c < 0 for c in cs), min_clearance_mm=min(cs),
        sim_time_s=samples[-1].t_s, wall_time_s=time.perf_counter() - wall0,
        gait_switches=gait_switches(with_gait), trajectory=samples, series=series,
        end=end, end_detail=detail, plan_duration_s=plan.duration_s)
