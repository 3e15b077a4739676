"""Several robots under one router: ``snakectl router`` in its own process on a fresh
loopback port, two daemons (lockstep rigs, robots ``alpha`` and ``beta``) whose sessions,
pose streams and operators all connect to it, and ``snakectl status --all`` listing every
robot that is up. A command for one robot reaches that robot only."""

from __future__ import annotations

import dataclasses
import json
import threading
from pathlib import Path

import pytest

from drivers import messages as m
from drivers.loopback import free_ports
from drivers.zenoh_bus import alive_robots
from drivers.zenoh_config import ZenohConfig, keys, open_session, router_config
from firmware_host.lifecycle import LifecycleState as State
from gaits.errors import ConfigError
from sim.assembly import SimRobotConfig, WorldSettings
from sim.world import World
from snakectl.cli import main
from snakectl.config import REPO_ROOT
from snakectl.lockstep import LockstepRig, RigSettings, rig_daemon_config
from snakectl.process_rig import SNAKECTL, Child
from tests.support import EDS

pytestmark = pytest.mark.processes  # the router is a process of its own


@pytest.fixture
def router():
    endpoint = f"tcp/127.0.0.1:{free_ports(1)[0]}"
    child = Child("router", [*SNAKECTL, "router", "--listen", endpoint])
    try:
        child.wait_line("out", r"^snakectl router: listening on " + endpoint, 30.0)
        yield endpoint
    finally:
        assert child.stop(10.0) == 0, child.tail()


def _rig(robot, tables, maps, name: str, router: str) -> LockstepRig:
    settings = RigSettings(robot=SimRobotConfig(world=WorldSettings(World.ARTICULATED)),
                           daemon=rig_daemon_config().replace(rate_hz=100.0),
                           pose_session="own", router=router)
    return LockstepRig(dataclasses.replace(robot, name=name), tables, maps, EDS, settings)


def _status_all(capsys, rigs, router: str, *extra: str) -> tuple[int, str, str]:
    """``snakectl status --all`` on a thread while the rigs cycle (their daemons publish
    status at 10 Hz of their clock)."""
    out: dict[str, int] = {}
    t = threading.Thread(target=lambda: out.setdefault(
        "rc", main(["status", "--all", "--connect", router, "--timeout", "5", *extra])))
    t.start()
    for _ in range(2000):
        if not t.is_alive():
            break
        for r in rigs:
            r.run(0.05)
    t.join(10.0)
    got = capsys.readouterr()
    return out["rc"], got.out, got.err


def test_two_robots_behind_one_router(robot, tables, maps, router, capsys):
    with _rig(robot, tables, maps, "alpha", router) as a:
        with _rig(robot, tables, maps, "beta", router) as b:
            for r in (a, b):
                r.publish_first_pose()
            rc, text, _ = _status_all(capsys, (a, b), router, "--json")
            assert rc == 0
            doc = json.loads(text)
            assert [r["robot"] for r in doc["robots"]] == ["alpha", "beta"]
            for row in doc["robots"]:
                assert row["status"] is not None and row["status"]["state"] == "inactive"
                assert row["status"]["schema"] == m.Status.SCHEMA

            # a command for alpha, through the router, reaches alpha only
            assert a.command("start").ok
            bad = a.ask(a.keys.cmd, b'{"cmd": "stop", "extra": 1}', m.CommandReply)
            assert not bad.ok and [p.field for p in bad.reasons] == ["extra"]
            a.run(0.5)
            b.run(0.5)
            assert a.controller.state is State.ACTIVE and a.daemon.commands_malformed == 1
            assert b.controller.state is State.INACTIVE and b.daemon.commands_malformed == 0
            # beta's own operator is answered by beta
            assert b.ask(b.keys.cmd, m.encode(m.Command(cmd="pause")),
                         m.CommandReply).state == "inactive"

            rc, text, _ = _status_all(capsys, (a, b), router)
            lines = text.splitlines()
            assert rc == 0 and [ln.split()[0] for ln in lines] == ["alpha", "beta"]
            assert "active" in lines[0] and "inactive" in lines[1]
        # beta is gone: its token with it
        session = open_session(ZenohConfig.client("probe", router))
        try:
            assert alive_robots(session, 2.0) == ("alpha",)
        finally:
            session.close()
    rc, text, err = _status_all(capsys, (), router, "--timeout", "1")
    assert rc == 4 and text == "" and "no robot is up" in err


def test_the_router_file_must_be_a_routers(tmp_path):
    default = router_config(REPO_ROOT / "config" / "zenoh" / "router.json5")
    assert default.listen == ("tcp/127.0.0.1:7447",)  # loopback by default
    peer = Path(tmp_path / "peer.json5")
    peer.write_text('{mode: "peer", listen: {endpoints: ["tcp/127.0.0.1:7447"]}}')
    with pytest.raises(ConfigError, match="must be 'router'"):
        router_config(peer)
    with pytest.raises(ConfigError, match="--listen"):
        router_config(REPO_ROOT / "config" / "zenoh" / "router.json5", ("127.0.0.1:7447",))
    assert keys("alpha").alive == "snake/alpha/alive"


@pytest.mark.e2e  # a daemon, its drives and the CAN server in processes on the wall clock
def test_a_daemon_process_joins_the_router_as_a_client(robot, router, tmp_path):
    """``snakectl run`` of a robot named ``gamma`` (its own description file), a client of
    the router: ``snakectl status --all`` and ``snakectl cmd`` reach it through the router."""
    import os
    import subprocess
    import tomllib

    import tomli_w

    from firmware_host.config import default_config
    from snakectl.config import DEFAULT_ROBOT_FILE
    from snakectl.process_rig import ProcessRig

    raw = tomllib.loads(DEFAULT_ROBOT_FILE.read_text(encoding="utf-8"))
    raw["name"] = "gamma"
    robot_file = tmp_path / "gamma.toml"
    robot_file.write_text(tomli_w.dumps(raw), encoding="utf-8")
    config = default_config(REPO_ROOT).replace(
        rate_hz=100.0, realtime=False, heartbeat_period_s=0.2, heartbeat_timeout_s=0.6,
        drive_consumer_timeout_s=0.5)
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with ProcessRig(tmp_path, config, robot_file=robot_file, router=router) as rig:
        assert rig.endpoint == router and rig.config.bus["mode"] == "client"
        rig.start_server()
        rig.start_drives()
        rig.start_daemon()
        res = subprocess.run([*SNAKECTL, "status", "--all", "--connect", router, "--json"],
                             capture_output=True, text=True, env=env, timeout=60)
        assert res.returncode == 0, res.stdout + res.stderr
        rows = json.loads(res.stdout)["robots"]
        assert [r["robot"] for r in rows] == ["gamma"] and rows[0]["status"] is not None
        res = subprocess.run([*SNAKECTL, "cmd", "start", "--robot", "gamma", "--connect",
                              router, "--json"], capture_output=True, text=True, env=env,
                             timeout=60)
        assert res.returncode == 0, res.stdout + res.stderr
        assert json.loads(res.stdout)["state"] == "active"
        rc, summary = rig.stop_daemon(timeout_s=60.0)
        assert rc == 0 and summary is not None and summary["state"] == "active"
