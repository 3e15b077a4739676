"""MCAP log: read back with mcap's readers, schemas on every channel, counts, the Foxglove
picture, and what survives a writer killed hard or stopped by SIGTERM."""

from __future__ import annotations

import io
import json
import math
import signal
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest
from mcap.reader import make_reader

from drivers import messages as m
from drivers.recorder import (
    BODY_POINTS,
    TOPICS,
    Recorder,
    RecorderError,
    RecorderThread,
    read_log,
)
from gaits.errors import ConfigError
from tests.support.schemas import SchemaChecker

MS = 1_000_000  # ns
LOOP = m.LoopStats(period_ms_mean=10.0, period_ms_max=11.0, compute_ms_p99=0.5, overruns=0,
                   cycles=1)


def straight_body(x0_mm: float = 0.0) -> np.ndarray:
    x = np.linspace(-400.0, 400.0, BODY_POINTS) + x0_mm
    return np.column_stack([x, np.zeros(BODY_POINTS), np.zeros(BODY_POINTS)])


def write_session(path, n: int = 100) -> dict[str, int]:
    """Write n cycles of a daemon-like log; return what was written per topic."""
    sent = dict.fromkeys(TOPICS, 0)
    with Recorder(path, fsync=False, metadata={"robot": "testsnake"}) as rec:
        rec.plan(0, b'{"waypoints": [[0, 0], [100, 0]]}')
        rec.write(0, m.PlanReply(accepted=True, plan_id="p1", waypoints=2))
        rec.plan_path(0, [[0.0, 0.0], [100.0, 0.0], [200.0, 50.0]], plan_id="p1")
        rec.write(0, m.Command(cmd="start"))
        rec.write(0, m.CommandReply(ok=True, state="active"))
        sent.update({"/plan": 1, "/plan/reply": 1, "/foxglove/plan": 1, "/cmd": 1,
                     "/cmd/reply": 1})
        for i in range(n):
            t = i * 10 * MS
            rec.write(t, m.Pose(t_s=i * 0.01, x_mm=float(i), y_mm=0.0, theta_deg=2.0 * i,
                                seq=i))
            rec.write(t, m.JointState(t_s=i * 0.01, target_rad=(0.1,) * 12,
                                      actual_rad=(0.09,) * 12))
            sent["/pose"] += 1
            sent["/foxglove/pose"] += 1
            sent["/joints"] += 1
            if i % 10 == 0:
                rec.write(t, m.Status(t_s=i * 0.01, state="active", gait="tip", param=80.0,
                                      loop=LOOP))
                rec.body(t, straight_body(float(i)))
                sent["/status"] += 1
                sent["/foxglove/body"] += 1
        assert rec.counts == sent
    return sent


def test_read_back_with_mcap_reader_counts_and_schemas(tmp_path):
    path = tmp_path / "log.mcap"
    sent = write_session(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        channels = summary.channels
        assert {c.topic for c in channels.values()} == set(TOPICS)
        for c in channels.values():  # every channel has a schema
            assert c.schema_id != 0 and c.schema_id in summary.schemas
            assert summary.schemas[c.schema_id].encoding == "jsonschema"
            assert c.message_encoding == "json"
        stats = summary.statistics.channel_message_counts
        assert {channels[cid].topic: n for cid, n in stats.items()} == \
            {k: v for k, v in sent.items() if v}
        counted = dict.fromkeys(TOPICS, 0)
        for _, channel, _ in reader.iter_messages():
            counted[channel.topic] += 1
    assert counted == sent
    log = read_log(path)
    assert log.complete and log.counts() == sent


def test_every_message_validates_against_its_channel_schema(tmp_path):
    path = tmp_path / "log.mcap"
    write_session(path, n=30)
    checker = SchemaChecker()  # each schema checked against the metaschema once
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages():
            checker.validate(json.loads(message.data), schema.data)
            if channel.topic.startswith("/foxglove/"):
                assert schema.name.startswith("foxglove.")


def test_foxglove_pose_is_in_metres_with_a_unit_quaternion(tmp_path):
    path = tmp_path / "pose.mcap"
    with Recorder(path, fsync=False) as rec:
        rec.write(5 * 10**9 + 250, m.Pose(t_s=5.0, x_mm=1500.0, y_mm=-250.0, theta_deg=90.0,
                                          seq=1, frame="map"))
    [fox] = read_log(path).decoded("/foxglove/pose")
    assert fox["timestamp"] == {"sec": 5, "nsec": 250} and fox["frame_id"] == "map"
    assert fox["pose"]["position"] == {"x": 1.5, "y": -0.25, "z": 0.0}
    q = fox["pose"]["orientation"]
    assert math.hypot(q["x"], q["y"], q["z"], q["w"]) == pytest.approx(1.0)
    # rotation by theta about z: the heading (1, 0) turns into (cos, sin) = (0, 1)
    yaw = 2.0 * math.atan2(q["z"], q["w"])
    assert yaw == pytest.approx(math.pi / 2)


def test_body_line_strip_has_14_points_in_metres(tmp_path):
    path = tmp_path / "body.mcap"
    with Recorder(path, fsync=False) as rec:
        rec.body(0, straight_body())
        rec.body(10 * MS, straight_body()[:, :2])  # planar points get z = 0
    for scene in read_log(path).decoded("/foxglove/body"):
        [entity] = scene["entities"]
        [line] = entity["lines"]
        assert line["type"] == 0 and entity["id"] == "body"  # LINE_STRIP, replaced each time
        pts = np.array([[p["x"], p["y"], p["z"]] for p in line["points"]])
        assert pts.shape == (BODY_POINTS, 3)
        # the straight body spans its 800 mm length
        assert np.linalg.norm(pts[-1] - pts[0]) == pytest.approx(0.8)


@pytest.mark.parametrize("points", [np.zeros((13, 3)), np.zeros((14, 4)),
                                    np.full((14, 3), np.nan), "abc"])
def test_bad_body_points_are_refused(tmp_path, points):
    with Recorder(tmp_path / "x.mcap", fsync=False) as rec, pytest.raises(RecorderError):
        rec.body(0, points)


def test_invalid_plan_bytes_are_kept_as_json(tmp_path):
    path = tmp_path / "plan.mcap"
    with Recorder(path, fsync=False) as rec:
        rec.plan(0, b"\xff not json")
        rec.plan(1, b'{"ok": 1}')  # JSON, not a plan
        rec.plan(2, b'{"version": "v", "robot": "r", "waypoints": []}')  # a plan's keys
    assert read_log(path).decoded("/plan") == [
        {"invalid_payload": "\ufffd not json"}, {"invalid_payload": '{"ok": 1}'},
        {"version": "v", "robot": "r", "waypoints": []}]


def test_misuse_is_a_recorder_error(tmp_path):
    rec = Recorder(tmp_path / "x.mcap", fsync=False)
    with pytest.raises(RecorderError, match="unknown topic"):
        rec.write_raw("/nope", 0, b"{}")
    with pytest.raises(RecorderError, match="log_time_ns"):
        rec.write_raw("/plan", -1, b"{}")
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(RecorderError, match="after close"):
        rec.write(0, m.Command(cmd="stop"))
    with pytest.raises(RecorderError, match="cannot create"):
        Recorder(tmp_path / "missing-dir" / "x.mcap")


def test_flush_follows_log_time_not_message_count(tmp_path):
    rec = Recorder(tmp_path / "x.mcap", fsync=False, flush_period_s=1.0)
    flushes = [rec.maybe_flush(t * 100 * MS) for t in range(31)]  # 0 .. 3 s in 0.1 s steps
    assert sum(flushes) == 3  # at 1, 2 and 3 s
    # log time that goes back (a restarted clock) does not stop the flushing
    assert not rec.maybe_flush(0) and not rec.maybe_flush(500 * MS) and rec.maybe_flush(10**9)
    rec.close()


_WRITER = textwrap.dedent("""
    import signal, sys, time
    from drivers import messages as m
    from drivers.recorder import Recorder

    rec = Recorder(sys.argv[1], flush_period_s=0.5)
    if sys.argv[2] == "term":  # what the daemon does: finish the log on SIGTERM
        def stop(signum, frame):
            rec.close()
            sys.exit(0)
        signal.signal(signal.SIGTERM, stop)
    for i in range(250):  # 2.5 s of log time at 100 Hz
        rec.write(i * 10_000_000, m.Pose(t_s=i * 0.01, x_mm=i, y_mm=0.0, theta_deg=0.0,
                                         seq=i))
    print("written", flush=True)
    time.sleep(60)  # a writer that runs on until the test kills it: what is under test
""")


def _run_writer(path, mode: str, sig: int) -> int:
    proc = subprocess.Popen([sys.executable, "-c", _WRITER, str(path), mode],
                            stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == "written"
        proc.send_signal(sig)
        return proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_killed_writer_loses_at_most_the_last_second(tmp_path):
    path = tmp_path / "killed.mcap"
    assert _run_writer(path, "kill", signal.SIGKILL) == -signal.SIGKILL
    log = read_log(path)
    assert not log.complete  # no summary: the writer never finished
    times = [t for topic, t, _ in log.messages if topic == "/pose"]
    last_written_ns = 249 * 10 * MS
    assert times == [i * 10 * MS for i in range(len(times))]  # a prefix, in order
    assert last_written_ns - times[-1] <= 10**9
    assert {c.topic for c in log.channels.values()} == set(TOPICS)
    assert all(c.schema_id in log.schemas for c in log.channels.values())


def test_sigterm_path_finalises_the_file(tmp_path):
    path = tmp_path / "term.mcap"
    assert _run_writer(path, "term", signal.SIGTERM) == 0
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics.message_count == 2 * 250
    log = read_log(path)
    assert log.complete and log.counts()["/pose"] == 250


def test_torn_file_reads_up_to_the_tear(tmp_path):
    path = tmp_path / "log.mcap"
    write_session(path, n=200)
    data = path.read_bytes()
    full = read_log(path).messages
    previous = 0
    for cut in (200, len(data) // 3, len(data) // 2, len(data) - 5):
        got = read_log(io.BytesIO(data[:cut])).messages
        assert got == full[:len(got)] and len(got) >= previous
        previous = len(got)


def test_not_an_mcap_file(tmp_path):
    path = tmp_path / "x.mcap"
    path.write_bytes(b"hello world, not mcap")
    with pytest.raises(RecorderError, match="not an MCAP"):
        read_log(path)


def test_recorder_thread_writes_everything_queued(tmp_path):
    path = tmp_path / "thread.mcap"
    with RecorderThread(Recorder(path, fsync=False)) as rt:
        body = straight_body()
        for i in range(200):
            t = i * 10 * MS
            rt.write(t, m.Pose(t_s=i * 0.01, x_mm=float(i), y_mm=0.0, theta_deg=0.0, seq=i))
            body[:, 0] += 1.0  # the caller reuses its array: the queued copy is unaffected
            rt.body(t, body)
        rt.plan(0, b'{"id": "p"}')
        rt.plan_path(0, [[0, 0], [1, 1]])
        rt.write(0, m.Command(cmd="stop", param=1.0))  # invalid: counted, thread goes on
    assert rt.dropped == 0 and rt.errors == 1 and isinstance(rt.last_error, m.MessageError)
    log = read_log(path)
    assert log.complete
    counts = log.counts()
    assert counts["/pose"] == counts["/foxglove/pose"] == counts["/foxglove/body"] == 200
    assert counts["/plan"] == counts["/foxglove/plan"] == 1 and counts["/cmd"] == 0
    xs = [s["entities"][0]["lines"][0]["points"][0]["x"] for s in log.decoded("/foxglove/body")]
    assert xs == pytest.approx([(-400.0 + i + 1) / 1000.0 for i in range(200)])
    with pytest.raises(RecorderError):
        rt.write(0, m.Command(cmd="start"))


def test_recorder_thread_drops_instead_of_blocking(tmp_path):
    rec = Recorder(tmp_path / "slow.mcap", fsync=False)
    release = threading.Event()
    real = rec.write_raw

    def slow_write_raw(*args):
        release.wait(10.0)  # the disk is stuck
        real(*args)

    rec.write_raw = slow_write_raw  # type: ignore[method-assign]  # a stuck disk, on purpose
    rt = RecorderThread(rec, max_pending=5)
    for i in range(50):  # returns at once although nothing gets written
        rt.write_raw("/plan", i, b"{}")
    assert rt.dropped >= 50 - 5 - 1  # 5 queued, maybe 1 taken by the thread
    release.set()
    rt.close()
    assert read_log(tmp_path / "slow.mcap").counts()["/plan"] == 50 - rt.dropped


class ListSink:
    def __init__(self) -> None:
        self.got: list[tuple[str, int, bytes]] = []

    def publish(self, topic: str, log_time_ns: int, data: bytes) -> None:
        self.got.append((topic, log_time_ns, data))


def test_clock_offset_metadata_records_and_the_live_sink(tmp_path):
    path = tmp_path / "wall.mcap"
    sink = ListSink()
    t0 = 1_765_000_000 * 10**9  # 2025-12-06, Unix epoch ns
    with Recorder(path, fsync=False, metadata={"robot": "testsnake"}, clock_offset_ns=t0,
                  records={"scenario": {"map": "rooms.yaml", "seed": "4"}}, live=sink) as rec:
        rec.write(2 * 10**9, m.Pose(t_s=2.0, x_mm=0.0, y_mm=0.0, theta_deg=0.0, seq=0))
        rec.body(3 * 10**9, straight_body())
    contents = read_log(path)
    assert [(t, ns) for t, ns, _ in contents.messages] == [
        ("/pose", t0 + 2 * 10**9), ("/foxglove/pose", t0 + 2 * 10**9),
        ("/foxglove/body", t0 + 3 * 10**9)]
    assert sink.got == contents.messages  # the live view gets the file's bytes and times
    [fox_pose] = contents.decoded("/foxglove/pose")
    assert fox_pose["timestamp"] == {"sec": t0 // 10**9 + 2, "nsec": 0}  # wall time
    assert contents.decoded("/pose")[0]["t_s"] == 2.0  # the message keeps its own clock
    with open(path, "rb") as f:
        meta = {r.name: r.metadata for r in make_reader(f).iter_metadata()}
    assert meta == {"snakectl": {"robot": "testsnake"},
                    "scenario": {"map": "rooms.yaml", "seed": "4"}}


def test_no_file_only_the_live_sink_and_bad_metadata(tmp_path):
    sink = ListSink()
    with Recorder(None, live=sink) as rec:
        rec.write(5, m.Command(cmd="stop"))
        rec.flush()
    assert [(t, ns) for t, ns, _ in sink.got] == [("/cmd", 5)]
    with pytest.raises(RecorderError, match="after close"):
        rec.write(6, m.Command(cmd="stop"))
    with pytest.raises(ConfigError, match="seed"):
        Recorder(tmp_path / "x.mcap", records={"scenario": {"seed": 4}})
    with Recorder(None, clock_offset_ns=-10) as rec, pytest.raises(RecorderError,
                                                                   match="must be >= 0"):
        rec.write_raw("/cmd", 5, b"{}")
