"""Versions side by side (docs/bus.md#versions): a reader of what the daemon publishes
takes a payload of a newer daemon that added fields, and one of an older daemon that lacks
the optional ones; the daemon stays strict about what it is sent; a payload of a newer
``schema`` is refused on both sides, naming it. The daemon in lockstep for the last."""

from __future__ import annotations

import json
import threading

import msgspec
import pytest

from drivers import messages as m
from sim.assembly import SimRobotConfig, WorldSettings
from sim.world import World
from snakectl.lockstep import LockstepRig, RigSettings, rig_daemon_config
from tests.support import EDS

LOOP = m.LoopStats(period_ms_mean=10.0, period_ms_max=10.4, compute_ms_p99=0.6, overruns=0,
                   cycles=1000)
STATUS = m.Status(t_s=3.0, state="active", mode="plan", gait="tip", param=80.0,
                  plan_id="p1", waypoint=4, loop=LOOP,
                  drives=(m.DriveStatus(node=1, state="operation enabled"),))


def _newer(raw: dict) -> dict:
    """What a newer daemon might send: fields added at the top and inside the parts."""
    out = json.loads(json.dumps(raw))
    out["battery_v"] = 24.1
    out["loop"]["jitter_ms_p99"] = 0.2
    out["drives"][0]["temperature_c"] = 41.0
    out["fleet"] = {"site": "b2", "lane": [1, 2]}
    return out


def test_the_current_reader_takes_a_status_from_a_newer_daemon_with_added_fields():
    raw = json.loads(m.encode(STATUS))
    assert raw["schema"] == m.Status.SCHEMA == 1
    got = m.decode(json.dumps(_newer(raw)), m.Status)
    assert got == STATUS  # the fields it knows, as sent; the others ignored
    # the untrusted path (size, depth, duplicate keys) reads it the same
    assert m.decode_untrusted(json.dumps(_newer(raw)), m.Status, max_bytes=1 << 16) == STATUS
    # and a bad value of a known field is still refused, an added field never named
    bad = _newer(raw)
    bad["loop"]["overruns"] = -1
    with pytest.raises(m.MessageError) as info:
        m.decode(json.dumps(bad), m.Status)
    assert [p.field for p in info.value.problems] == ["loop.overruns"]


def test_the_current_reader_takes_the_payloads_of_an_older_daemon():
    """An older daemon wrote no ``schema`` and none of the optional fields added since:
    they take their defaults (schema 1, the first)."""
    old = {"t_s": 1.0, "state": "inactive",
           "loop": {"period_ms_mean": 10.0, "period_ms_max": 11.0, "compute_ms_p99": 1.0,
                    "overruns": 0, "cycles": 5}}
    got = m.decode(json.dumps(old), m.Status)
    assert got.schema == 1 and got.estimate is None and got.imu is None and got.faults == ()
    reply = m.decode(b'{"ok": true, "state": "active"}', m.CommandReply)
    assert reply.schema == 1 and reply.reasons == ()


@pytest.mark.parametrize("type_, msg", [
    (m.Status, STATUS),
    (m.JointState, m.JointState(t_s=1.0, target_rad=(0.0,) * 12, actual_rad=(0.1,) * 12)),
    (m.CommandReply, m.CommandReply(ok=True, state="active")),
    (m.PlanReply, m.PlanReply(accepted=True, plan_id="a", waypoints=3)),
])
def test_a_newer_schema_is_refused_naming_both_versions(type_, msg):
    raw = json.loads(m.encode(msg))
    raw["schema"] = type_.SCHEMA + 1
    with pytest.raises(m.MessageError) as info:
        m.decode(json.dumps(raw), type_)
    (p,) = info.value.problems
    assert p.field == "schema" and p.value == type_.SCHEMA + 1
    assert f"newer than the {type_.SCHEMA}" in p.problem


def _strict_copy(type_: type[m.Message], without: tuple[str, ...] = ()) -> type:
    """A strict decoder's type of the same fields (unknown fields refused, no ``schema``):
    what the clients before the versions rule decoded with."""
    fields = [(f.name, f.type, f.default if f.default is not msgspec.NODEFAULT else
               msgspec.NODEFAULT) for f in msgspec.structs.fields(type_)
              if f.name not in without]
    return msgspec.defstruct(type_.__name__, [(n, t) if d is msgspec.NODEFAULT else (n, t, d)
                                               for n, t, d in fields],
                             kw_only=True, forbid_unknown_fields=True)


def test_an_older_strict_reader_refuses_the_new_payloads_which_is_why_readers_are_tolerant():
    """The rule, checked: adding a field is compatible only for tolerant readers. A reader
    of the earlier releases refused any field it did not know, ``schema`` among them: it
    cannot read a status of this release, and that is the break the tolerance ends (from
    here, added fields are compatible and only a bump of ``schema`` is not)."""
    old_status = _strict_copy(m.Status, without=("schema",))
    data = m.encode(STATUS)
    with pytest.raises(msgspec.ValidationError, match="schema"):
        msgspec.json.decode(data, type=old_status)
    # without the new field it reads it: nothing else of the payload changed
    raw = json.loads(data)
    del raw["schema"]
    assert msgspec.json.decode(json.dumps(raw), type=old_status).state == "active"


def test_the_daemon_side_is_strict_about_what_it_is_sent():
    with pytest.raises(m.MessageError) as info:
        m.decode_untrusted(b'{"cmd": "stop", "priority": "high"}', m.Command)
    assert [(p.field, p.problem) for p in info.value.problems] == [
        ("priority", "unknown field of Command")]
    with pytest.raises(m.MessageError, match="unknown field of Pose"):
        m.decode(b'{"t_s": 0, "x_mm": 0, "y_mm": 0, "theta_deg": 0, "seq": 0, "z_mm": 3}',
                 m.Pose)
    with pytest.raises(m.MessageError, match="schema"):
        m.decode_untrusted(b'{"schema": 2, "cmd": "stop"}', m.Command)
    # an older client's command (no schema) and this one's are the same command
    assert m.decode_untrusted(b'{"cmd": "stop"}', m.Command) == m.decode_untrusted(
        m.encode(m.Command(cmd="stop")), m.Command)


@pytest.fixture(scope="module")
def rig(robot, tables, maps):
    config = rig_daemon_config().replace(rate_hz=100.0)
    settings = RigSettings(robot=SimRobotConfig(world=WorldSettings(World.ARTICULATED)),
                           daemon=config)
    with LockstepRig(robot, tables, maps, EDS, settings) as r:
        r.publish_first_pose()
        yield r


def test_the_daemon_refuses_careless_commands_with_reasons_and_keeps_running(rig):
    """A careless client: unknown fields, a newer schema, an oversized payload full of
    unknown fields; each is answered with its reasons and nothing changes."""
    assert rig.command("start").ok
    for payload, field in [
        (b'{"cmd": "stop", "priority": "high"}', "priority"),
        (b'{"schema": 2, "cmd": "estop"}', "schema"),
        (b'{"schema": 0, "cmd": "estop"}', "schema"),
        (json.dumps({"cmd": "estop", **{f"x{i}": i for i in range(800)}}).encode(), "$"),
        (json.dumps({"cmd": "estop", "pad": "y" * 3000}).encode(), "pad"),
    ]:
        reply = rig.ask(rig.keys.cmd, payload, m.CommandReply, max_cycles=50)
        assert not reply.ok and reply.state == "active", payload[:60]
        assert field in {p.field for p in reply.reasons}, reply.reasons
    # an older client's command, without schema, is taken
    assert rig.ask(rig.keys.cmd, b'{"cmd": "pause"}', m.CommandReply).ok
    assert rig.controller.state.value == "active"


def test_the_daemon_publishes_its_schema_and_a_tolerant_reader_reads_it(rig):
    got: list[bytes] = []
    lock = threading.Lock()

    def keep(sample) -> None:
        with lock:
            got.append(sample.payload.to_bytes())

    sub = rig.operator.declare_subscriber(rig.keys.status, keep)
    try:
        for _ in range(50):
            rig.run(0.1)
            with lock:
                if got:
                    break
    finally:
        sub.undeclare()
    assert got, "no status in 5 s of robot time"
    raw = json.loads(got[-1])
    assert raw["schema"] == m.Status.SCHEMA
    assert m.decode(json.dumps(_newer_status(raw)), m.Status).state == raw["state"]


def _newer_status(raw: dict) -> dict:
    out = dict(raw)
    out["added_by_a_newer_daemon"] = {"any": ["thing"]}
    out["loop"] = {**raw["loop"], "added": 1}
    return out
