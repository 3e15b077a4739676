"""`snakectl upload`, `cmd` and `status` against a fake daemon in the test process (a peer
listening on a fresh loopback port, answering like the daemon would)."""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from drivers.loopback import free_endpoint
from drivers.messages import (
    Command,
    CommandReply,
    LoopStats,
    MessageError,
    PlanReply,
    Problem,
    Status,
    decode,
    encode,
)
from drivers.zenoh_bus import declare_publisher, serve
from drivers.zenoh_config import DEFAULT_ENDPOINT, keys
from snakectl.cli import main
from snakectl.commands import _bus
from snakectl.config import load_robot
from tests.support import ROBOT

K = keys(ROBOT)
PLAN_OK = b'{"id": "p7", "waypoints": [[0, 0, 0], [1, 100, 0], [2, 200, 0]]}'


def fake_plan_handler(payload: bytes) -> bytes:
    """Accept a JSON object with a "waypoints" list; reject anything else with reasons."""
    try:
        plan = json.loads(payload)
    except ValueError:
        return encode(PlanReply(accepted=False, reasons=(
            Problem(field="$", value=None, problem="not JSON"),)))
    reasons = []
    if not isinstance(plan.get("id"), str):
        reasons.append(Problem(field="id", value=plan.get("id"), problem="missing"))
    if not plan.get("waypoints"):
        reasons.append(Problem(field="waypoints", value=plan.get("waypoints"),
                               problem="at least 2 waypoints"))
    if reasons:
        return encode(PlanReply(accepted=False, reasons=tuple(reasons)))
    return encode(PlanReply(accepted=True, plan_id=plan["id"],
                            waypoints=len(plan["waypoints"])))


def fake_cmd_handler(payload: bytes) -> bytes:
    try:
        cmd = decode(payload, Command)
    except MessageError as exc:
        return encode(CommandReply(ok=False, state="inactive", error=str(exc)))
    if cmd.cmd == "resume":
        return encode(CommandReply(ok=False, state="inactive", error="nothing to resume"))
    if cmd.cmd == "pause":
        raise RuntimeError("pause handler crashed")
    state = {"start": "active", "stop": "inactive", "estop": "estop",
             "gait": "active"}[cmd.cmd]
    return encode(CommandReply(ok=True, state=state))


@pytest.fixture
def daemon_with_services(daemon):
    received: list[bytes] = []

    def on_plan(payload: bytes) -> bytes:
        received.append(payload)
        return fake_plan_handler(payload)

    serve(daemon, K.plan, on_plan)
    serve(daemon, K.cmd, fake_cmd_handler)
    return received


def bus_args(endpoint, timeout="3"):
    return ["--robot-name", ROBOT, "--connect", endpoint, "--timeout", timeout]


def test_cli_default_endpoint_is_the_bus_default():
    assert _bus.DEFAULT_ENDPOINT == DEFAULT_ENDPOINT


def test_upload_accepted(tmp_path, capsys, daemon_with_services, endpoint):
    plan = tmp_path / "plan.json"
    plan.write_bytes(PLAN_OK)
    assert main(["upload", str(plan), *bus_args(endpoint)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("accepted: plan p7, 3 waypoint(s)")
    assert daemon_with_services == [PLAN_OK]  # the file's bytes, unchanged


def test_upload_rejected_lists_every_reason(tmp_path, capsys, daemon_with_services, endpoint):
    plan = tmp_path / "plan.json"
    plan.write_text('{"waypoints": []}')
    assert main(["upload", str(plan), *bus_args(endpoint)]) == 3
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("rejected: 2 reason(s)")
    assert out[1].strip() == "id = None: missing"
    assert out[2].strip() == "waypoints = []: at least 2 waypoints"


def test_upload_json_output(tmp_path, capsys, daemon_with_services, endpoint):
    plan = tmp_path / "plan.json"
    plan.write_text("not json at all")
    assert main(["upload", str(plan), *bus_args(endpoint), "--json"]) == 3
    reply = json.loads(capsys.readouterr().out)
    assert reply["accepted"] is False and reply["reasons"][0]["problem"] == "not JSON"


def test_upload_missing_file_is_a_user_error(tmp_path, capsys, endpoint):
    assert main(["upload", str(tmp_path / "nope.json"), *bus_args(endpoint)]) == 2
    assert "cannot be read" in capsys.readouterr().err


def test_upload_timeout_names_key_and_endpoint(tmp_path, capsys, daemon, endpoint):
    plan = tmp_path / "plan.json"
    plan.write_bytes(PLAN_OK)
    assert main(["upload", str(plan), *bus_args(endpoint, "0.3")]) == 4
    err = capsys.readouterr().err
    assert K.plan in err and endpoint in err and "0.3 s" in err


def test_nobody_listening_is_exit_4(tmp_path, capsys):
    plan = tmp_path / "plan.json"
    plan.write_bytes(PLAN_OK)
    nowhere = free_endpoint()
    assert main(["upload", str(plan), *bus_args(nowhere)]) == 4
    assert nowhere in capsys.readouterr().err


@pytest.mark.parametrize("argv, code, text", [
    (["start"], 0, "start: ok, state active"),
    (["estop"], 0, "estop: ok, state estop"),
    (["gait", "--gait", "tip", "--param", "80", "--once"], 0, "gait: ok, state active"),
    (["resume"], 3, "resume: refused: nothing to resume (state inactive)"),
])
def test_cmd_replies(capsys, daemon_with_services, endpoint, argv, code, text):
    assert main(["cmd", *argv, *bus_args(endpoint)]) == code
    assert capsys.readouterr().out.strip() == text


def test_cmd_gait_keeps_the_gait_alive_then_stops(capsys, daemon, endpoint):
    """The deadman: the gait is repeated every --keepalive until --duration, then stopped."""
    seen: list[tuple[float, str]] = []

    def on_cmd(payload: bytes) -> bytes:
        cmd = decode(payload, Command)
        seen.append((time.monotonic(), cmd.cmd))
        return encode(CommandReply(ok=True, state="active"))

    serve(daemon, K.cmd, on_cmd)
    argv = ["cmd", "gait", "--gait", "tip", "--param", "80", "--keepalive", "0.05",
            "--duration", "0.5", *bus_args(endpoint)]
    assert main(argv) == 0
    cmds = [c for _, c in seen]
    assert cmds[-1] == "stop" and set(cmds[:-1]) == {"gait"} and len(cmds) >= 5
    gaps = np.diff([t for t, c in seen if c == "gait"])
    assert gaps.max() < 0.5  # always within the daemon's default operator timeout
    assert "stop: ok" in capsys.readouterr().out


def test_cmd_handler_failure_is_exit_3(capsys, daemon_with_services, endpoint):
    assert main(["cmd", "pause", *bus_args(endpoint)]) == 3
    assert "pause handler crashed" in capsys.readouterr().err


def test_cmd_json(capsys, daemon_with_services, endpoint):
    assert main(["cmd", "stop", *bus_args(endpoint), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"schema": 1, "ok": True,
                                                   "state": "inactive", "error": None,
                                                   "reasons": []}


@pytest.mark.parametrize("argv", [["gait"], ["gait", "--gait", "tip"],
                                  ["start", "--gait", "tip", "--param", "1"]])
def test_cmd_gait_options_are_checked_before_sending(capsys, endpoint, argv):
    assert main(["cmd", *argv, *bus_args(endpoint)]) == 2
    assert "invalid Command" in capsys.readouterr().err


def test_cmd_timeout(capsys, daemon, endpoint):
    assert main(["cmd", "start", *bus_args(endpoint, "0.2")]) == 4
    assert K.cmd in capsys.readouterr().err


def test_robot_name_defaults_to_the_robot_description(capsys, daemon, endpoint):
    name = load_robot().name
    assert main(["cmd", "start", "--connect", endpoint, "--timeout", "0.2"]) == 4
    assert f"snake/{name}/cmd" in capsys.readouterr().err


def test_bad_robot_name_is_a_user_error(capsys, endpoint):
    assert main(["cmd", "start", "--robot-name", "a/b", "--connect", endpoint]) == 2


LOOP = LoopStats(period_ms_mean=10.0, period_ms_max=10.8, compute_ms_p99=0.42, overruns=1,
                 cycles=500)


@pytest.fixture
def publishing(daemon):
    """The fake daemon publishes a status (and some garbage) every 20 ms until the test ends."""
    stop = threading.Event()
    pub = declare_publisher(daemon, K.status, Status)

    def loop():
        i = 0
        while not stop.wait(0.02):
            pub.put(Status(t_s=0.02 * i, state="active", gait="tip", param=80.0,
                           plan_id="p7", waypoint=i, faults=(), loop=LOOP))
            daemon.put(K.status, b'{"garbage": true}')
            i += 1

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    yield
    stop.set()
    thread.join()


def test_status_once(capsys, publishing, endpoint):
    assert main(["status", *bus_args(endpoint)]) == 0
    out = capsys.readouterr().out
    [line] = out.splitlines()
    assert "active" in line and "gait tip 80" in line and "overruns 1/500" in line


def test_status_follow_json_lines(capsys, publishing, endpoint):
    assert main(["status", "--follow", "--count", "5", "--json", *bus_args(endpoint)]) == 0
    out, err = capsys.readouterr()
    lines = [decode(line, Status) for line in out.splitlines()]
    assert len(lines) == 5
    waypoints = [s.waypoint for s in lines]
    assert waypoints == sorted(waypoints)  # in order
    assert "malformed" in err  # the garbage was counted and reported, not fatal


def test_status_timeout_when_nothing_is_published(capsys, daemon, endpoint):
    assert main(["status", "--follow", *bus_args(endpoint, "0.3")]) == 4
    err = capsys.readouterr().err
    assert "no status on" in err and K.status in err and "0.3 s" in err


def test_snakectl_executable_end_to_end(tmp_path, daemon_with_services, endpoint):
    plan = tmp_path / "plan.json"
    plan.write_bytes(PLAN_OK)
    exe = [sys.executable, "-m", "snakectl"]
    done = subprocess.run([*exe, "upload", str(plan), *bus_args(endpoint), "--json"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["plan_id"] == "p7"
    done = subprocess.run([*exe, "cmd", "resume", *bus_args(endpoint)], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 3


def test_robot_name_after_the_subcommand_as_the_issue_spells_it():
    """``snakectl upload plan.json --robot NAME``: the issue's spelling, while
    ``snakectl --robot FILE`` before the sub-command stays the description file."""
    from snakectl.cli import build_parser

    args = build_parser().parse_args(["--robot", "r.toml", "upload", "p.json", "--robot", "s9"])
    assert args.robot == "r.toml" and args.robot_name == "s9"
    args = build_parser().parse_args(["cmd", "start", "--robot-name", "s8"])
    assert args.robot is None and args.robot_name == "s8"
