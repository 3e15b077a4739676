"""The live view: a client speaking Foxglove's WebSocket protocol (v1, as the spec of
foxglove/ws-protocol gives it) connects to the server the daemon's log feeds, sees every
channel advertised with its schema, and receives the messages — of a lockstep run too. A
client that does not read is dropped, never waited on. The client is
:class:`tests.support.foxglove_client.Client`, written from the protocol's spec, not with
Foxglove's code.
"""

from __future__ import annotations

import json
import threading
import time

import pytest
from mcap.reader import make_reader

from drivers import messages as m
from drivers.foxglove_live import LiveView, LiveViewError
from drivers.recorder import TOPICS, Recorder, read_log, wall_offset_ns
from snakectl.lockstep import LockstepRig, RigSettings, rig_daemon_config
from tests.support import EDS
from tests.support.foxglove_client import Client, drain
from tests.support.schemas import SchemaChecker

LOOP = m.LoopStats(period_ms_mean=10.0, period_ms_max=11.0, compute_ms_p99=0.5, overruns=0,
                   cycles=1)
T0_NS = 1_765_000_000 * 10**9  # a wall time in 2025, Unix epoch ns


@pytest.fixture
def view():
    with LiveView(0, backlog=64) as v:
        yield v


def test_every_topic_is_advertised_with_its_schema(view):
    c = Client(view.port)
    try:
        c.read_advertised(len(TOPICS))
        assert c.info is not None and c.info["op"] == "serverInfo"
        assert set(c.channels) == set(TOPICS)
        for topic, (name, schema, _) in TOPICS.items():
            ch = c.channels[topic]
            assert ch["encoding"] == "json" and ch["schemaEncoding"] == "jsonschema"
            assert ch["schemaName"] == name
            assert json.loads(ch["schema"]) == json.loads(json.dumps(schema))
    finally:
        c.close()


def publish_until_seen(rec: Recorder, c: Client, topics: set[str], n_max: int = 2000) -> int:
    """Write a pose and a status each step until ``c`` has seen ``topics`` (the subscription
    reaches the server some time after it is sent); the step count."""
    for i in range(n_max):
        t = i * 10_000_000
        rec.write(t, m.Pose(t_s=i * 0.01, x_mm=1000.0, y_mm=-500.0, theta_deg=90.0, seq=i))
        rec.write(t, m.Status(t_s=i * 0.01, state="active", loop=LOOP))
        try:
            while True:
                c.read(timeout_s=0.01)
        except TimeoutError:
            pass
        if topics <= c.topics_seen():
            return i
    raise AssertionError(f"not seen after {n_max} steps: {topics - c.topics_seen()}")


def test_messages_arrive_at_the_log_time_and_validate(view):
    rec = Recorder(None, live=view, clock_offset_ns=T0_NS)  # no file: only the live view
    c = Client(view.port)
    schemas = SchemaChecker()
    try:
        c.read_advertised(len(TOPICS))
        c.subscribe("/foxglove/pose", "/status")
        steps = publish_until_seen(rec, c, {"/foxglove/pose", "/status"})
        for topic, log_ns, payload in c.messages:
            doc = json.loads(payload)
            schemas.validate(doc, c.channels[topic]["schema"])
            # the log time is the caller's time plus the offset: wall time, not 1970
            assert T0_NS <= log_ns <= T0_NS + steps * 10_000_000
            if topic == "/foxglove/pose":  # stamped with the same wall time, in metres
                assert doc["timestamp"]["sec"] * 10**9 + doc["timestamp"]["nsec"] == log_ns
                assert doc["pose"]["position"] == {"x": 1.0, "y": -0.5, "z": 0.0}
            else:  # the message keeps its own clock
                assert doc["t_s"] == pytest.approx((log_ns - T0_NS) / 1e9)
        assert view.errors == 0 and view.published >= 2 * steps
        rec.close()
    finally:
        c.close()


def test_a_client_that_does_not_read_is_dropped_not_waited_on(view):
    """One client subscribes and never reads; 40 MB go out. Every publish returns (the test
    would hang otherwise), a reading client gets the last message, and the silent one, when
    it reads at last, finds far fewer messages than were sent: dropped, not queued."""
    silent, reader = Client(view.port, max_size=None), Client(view.port, max_size=None)
    try:
        for c in (silent, reader):
            c.read_advertised(len(TOPICS))
            c.subscribe("/foxglove/body")
        rec = Recorder(None, live=view)
        blob = json.dumps({"deletions": [], "entities": [], "pad": "x" * 20_000}).encode()
        # the subscriptions are in once the reader hears a message
        for i in range(5000):
            rec.write_raw("/foxglove/body", i, blob)
            try:
                reader.read(timeout_s=0.01)
                break
            except TimeoutError:
                pass
        assert reader.messages, "the reader's subscription never took effect"
        n = 2000
        last = json.dumps({"deletions": [], "entities": [], "last": True}).encode()
        got_last = threading.Event()

        def read_all() -> None:
            try:
                while not got_last.is_set():
                    reader.read(timeout_s=30)
                    if reader.messages[-1][2] == last:
                        got_last.set()
            except Exception:
                pass

        thread = threading.Thread(target=read_all, daemon=True)
        thread.start()
        done = threading.Event()

        def publish() -> None:
            for i in range(n):
                rec.write_raw("/foxglove/body", 10_000 + i, blob)
            rec.write_raw("/foxglove/body", 10_000 + n, last)
            done.set()

        pub = threading.Thread(target=publish, daemon=True)
        pub.start()
        pub.join(120)  # a deadlock guard, not a measure: publishing never waits
        assert done.is_set(), "publishing blocked on a client that does not read"
        thread.join(60)
        assert got_last.is_set(), "the reading client did not get the last message"
        received = 0
        try:
            while True:
                silent.read(timeout_s=1.0)
                received += 1
        except Exception:  # timeout once drained, or the server closed the connection
            pass
        assert received < n // 2, f"the silent client got {received} of {n}: not dropped"
        assert view.errors == 0
    finally:
        silent.close()
        reader.close()


def test_a_taken_port_is_a_clear_error(view):
    with pytest.raises(LiveViewError, match=f"127.0.0.1:{view.port}"):
        LiveView(view.port)
    with pytest.raises(LiveViewError, match="70000"):
        LiveView(70000)


def test_wall_offset_maps_the_clock_reading_to_the_wall_time():
    off = wall_offset_ns(12.5, T0_NS)
    assert round(12.5 * 1e9) + off == T0_NS
    assert wall_offset_ns(0.0, T0_NS) == T0_NS  # simulated time 0 at the start


# ----------------------------------------------------------------- a lockstep run, live
def plan_json(robot_name: str) -> bytes:
    wps = [{"t_s": 0.0, "x_mm": 0.0, "y_mm": 0.0, "theta_deg": 0.0, "gait": "rectilinear",
            "param": 0.0},
           {"t_s": 30.0, "x_mm": 360.0, "y_mm": 0.0, "theta_deg": 0.0, "gait": "rectilinear",
            "param": 0.0}]
    return json.dumps({"version": "snakectl.plan/1", "robot": robot_name,
                       "created": "2026-12-14T00:00:00+00:00", "map": "test",
                       "waypoints": wps}).encode()


def test_a_lockstep_run_is_served_live_and_logged_at_wall_time(robot, tables, maps, tmp_path):
    log = tmp_path / "run.mcap"
    before_ns = time.time_ns()
    settings = RigSettings(daemon=rig_daemon_config().replace(rate_hz=100.0, record=log),
                           foxglove_port=0,
                           log_metadata=(("map", "test"), ("seed", "3")))
    live = {"/joints", "/status", "/pose", "/foxglove/pose", "/foxglove/body",
            "/foxglove/plan", "/plan/reply", "/cmd/reply"}
    with LockstepRig(robot, tables, maps, EDS, settings) as rig:
        assert rig.live is not None and rig.live.host == "127.0.0.1"
        c = Client(rig.live.port)
        try:
            c.read_advertised(len(TOPICS))
            assert set(c.channels) == set(TOPICS)
            c.subscribe(*sorted(live))
            rig.publish_first_pose()
            for _ in range(500):  # until the subscriptions are in (cycles, not sleeps)
                rig.cycle()
                drain(c)
                if "/joints" in c.topics_seen():
                    break
            assert rig.upload(plan_json(robot.name)).accepted
            assert rig.command("start").ok
            rig.run(1.0)
            for _ in range(200):
                drain(c)
                if live <= c.topics_seen():
                    break
            assert live <= c.topics_seen(), live - c.topics_seen()
            sim_end_s = rig.clock()
        finally:
            c.close()
    after_ns = time.time_ns()
    # the live messages are the logged ones: same bytes at the same log time
    logged = {(t, ns, data) for t, ns, data in read_log(log).messages}
    assert all(msg in logged for msg in c.messages)
    # log time is wall time: between the start and the end of the run plus simulated time
    contents = read_log(log)
    assert contents.complete
    schemas = {c.topic: contents.schemas[c.schema_id].data for c in contents.channels.values()}
    checker = SchemaChecker()
    for topic, _, data in contents.messages:  # Foxglove's schemas, and the project's
        checker.validate(json.loads(data), schemas[topic])
    times = [ns for _, ns, _ in contents.messages]
    assert before_ns <= min(times) and max(times) <= after_ns + sim_end_s * 1e9
    # one offset: simulated time (kept in the messages) + the start's wall time = log time
    with open(log, "rb") as f:
        meta = {r.name: r.metadata for r in make_reader(f).iter_metadata()}
    start_ns = int(meta["snakectl"]["start_time_ns"])
    for topic in ("/joints", "/status"):
        for (_, ns, data) in (x for x in contents.messages if x[0] == topic):
            assert abs(ns - start_ns - json.loads(data)["t_s"] * 1e9) < 1e3  # < 1 µs
    assert meta["snakectl"]["robot"] == robot.name
    assert meta["snakectl"]["version"] and meta["snakectl"]["git_revision"]
    assert "simulated" in meta["snakectl"]["clock"]
    assert json.loads(meta["robot"]["name"]) == robot.name
    assert len(json.loads(meta["robot"]["joints"])) == robot.joint_count
    assert json.loads(meta["daemon_config"]["rate_hz"]) == 100.0
    assert meta["scenario"] == {"map": "test", "seed": "3"}


@pytest.mark.e2e
def test_snakectl_scenario_foxglove_and_record(tmp_path, capsys):
    """The command line end to end: ``snakectl scenario corridor --foxglove 0 --record``
    says where the live view is, and the log holds the scenario's metadata at wall time."""
    from snakectl.cli import main

    log = tmp_path / "corridor.mcap"
    before_ns = time.time_ns()
    code = main(["scenario", "corridor", "--time-limit", "3", "--seed", "7", "--foxglove",
                 "0", "--record", str(log), "--json"])
    after_ns = time.time_ns()
    assert code in (0, 1)  # ran (3 s do not reach the goal)
    err = capsys.readouterr().err
    assert "live view on ws://127.0.0.1:" in err
    with open(log, "rb") as f:
        meta = {r.name: r.metadata for r in make_reader(f).iter_metadata()}
    sc = meta["scenario"]
    assert sc["map"].endswith("corridor.yaml") and sc["seed"] == "7"
    assert sc["start"] == "700,1000,90" and sc["goal"] == "8800,4900"  # the scenario file's
    times = [ns for _, ns, _ in read_log(log).messages]
    assert before_ns <= min(times) <= max(times) <= after_ns + 10 * 10**9


def test_a_viewer_that_connects_late_still_gets_the_plan(view):
    rec = Recorder(None, live=view)
    rec.plan_path(0, [[0.0, 0.0], [1000.0, 0.0]], plan_id="7")  # before anyone listens
    rec.write(0, m.PlanReply(accepted=True, plan_id="7", waypoints=2))
    c = Client(view.port)
    try:
        c.read_advertised(len(TOPICS))
        c.subscribe("/foxglove/plan", "/plan/reply", "/status")
        publish_until_seen(rec, c, {"/foxglove/plan", "/plan/reply", "/status"})
        [(_, ns, data)] = [x for x in c.messages if x[0] == "/foxglove/plan"]
        assert ns == 0 and json.loads(data)["entities"][0]["id"] == "7"  # as first sent
        assert view.errors == 0
    finally:
        c.close()
