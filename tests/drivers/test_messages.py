"""Wire types: JSON round trips, and refusals that list every problem with field and value."""

from __future__ import annotations

import json
import math
import tomllib

import pytest

from drivers.messages import (
    COMMANDS,
    MESSAGE_TYPES,
    Command,
    CommandReply,
    JointState,
    LoopStats,
    MessageError,
    PlanReply,
    Pose,
    Problem,
    Status,
    decode,
    decode_untrusted,
    encode,
    json_schema,
)
from gaits.errors import SnakectlError
from gaits.robot import robot_from_mapping
from snakectl.config import DEFAULT_ROBOT_FILE

LOOP = LoopStats(period_ms_mean=10.0, period_ms_max=10.4, compute_ms_p99=0.6, overruns=0,
                 cycles=1000)
EXAMPLES = [
    Pose(t_s=1.5, x_mm=-120.0, y_mm=30.5, theta_deg=90.0, seq=7),
    JointState(t_s=2.0, target_rad=tuple(0.1 * i - 0.5 for i in range(12)),
               actual_rad=(0.0,) * 12),
    Status(t_s=3.0, state="active", gait="tip", param=80.0, plan_id="p1", waypoint=4,
           faults=("node 3 heartbeat lost",), loop=LOOP),
    Status(t_s=0.0, state="inactive", loop=LOOP),
    Command(cmd="start"),
    Command(cmd="gait", gait="rectilinear", param=1e-3),
    CommandReply(ok=False, state="inactive", error="no plan"),
    PlanReply(accepted=False, waypoints=3,
              reasons=(Problem(field="waypoints[2].t_s", value=1.0, problem="not increasing"),)),
    PlanReply(accepted=True, plan_id="abc", waypoints=100),
]


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_round_trip_is_identity(msg):
    data = encode(msg)
    assert decode(data, type(msg)) == msg
    json.loads(data)  # plain JSON that any client can read


def test_pose_wire_fields_and_defaults():
    raw = json.loads(encode(Pose(t_s=0.0, x_mm=1.0, y_mm=2.0, theta_deg=3.0, seq=0)))
    assert raw == {"schema": 1, "t_s": 0.0, "x_mm": 1.0, "y_mm": 2.0, "theta_deg": 3.0,
                   "frame": "world", "seq": 0}


def test_every_problem_is_listed_with_field_and_value():
    bad = b'{"t_s": -1, "x_mm": "a", "theta_deg": 1e999, "seq": -2, "extra": 1}'
    with pytest.raises(MessageError) as info:
        decode(bad, Pose)
    problems = {p.field: p for p in info.value.problems}
    assert set(problems) == {"t_s", "x_mm", "y_mm", "theta_deg", "seq", "extra"}
    assert problems["t_s"].value == -1
    assert problems["x_mm"].value == "a"
    assert problems["y_mm"].problem == "missing"
    # a JSON value: JSON has no infinity, so the value says it in text
    assert problems["theta_deg"].value == "inf" and problems["theta_deg"].problem == \
        "not finite"
    assert "unknown field" in problems["extra"].problem
    text = str(info.value)
    assert text.startswith("invalid Pose:") and "x_mm = 'a'" in text
    assert isinstance(info.value, SnakectlError)


def test_joint_state_ranges_are_checked_per_element_and_both_lists_agree():
    raw = {"t_s": 0.0, "target_rad": [0.0] * 12, "actual_rad": [0.0] * 11 + [4.0]}
    with pytest.raises(MessageError) as info:
        decode(json.dumps(raw), JointState)
    assert [(p.field, p.value) for p in info.value.problems] == [("actual_rad[11]", 4.0)]
    raw["actual_rad"] = [0.0] * 11
    with pytest.raises(MessageError) as info:
        decode(json.dumps(raw), JointState)
    assert [(p.field, p.value) for p in info.value.problems] == [("actual_rad", 11)]
    raw["target_rad"] = raw["actual_rad"] = []
    with pytest.raises(MessageError, match="target_rad"):
        decode(json.dumps(raw), JointState)


def _robot_with_joints(n: int):
    """The robot description of this checkout cut to ``n`` joints (n + 1 links)."""
    raw = tomllib.loads(DEFAULT_ROBOT_FILE.read_text(encoding="utf-8"))
    raw["joints"] = raw["joints"][:n]
    raw["link_count"] = n + 1
    return robot_from_mapping(raw)


@pytest.mark.parametrize("n", [12, 8])
def test_joint_states_are_checked_against_the_robot_they_are_given(n):
    """The joint count is the robot description's, not a constant of the wire."""
    robot = _robot_with_joints(n)
    assert robot.joint_count == n
    ok = JointState(t_s=1.0, target_rad=(0.1,) * n, actual_rad=(0.0,) * n)
    assert decode(encode(ok, robot), JointState, robot) == ok
    short = JointState(t_s=1.0, target_rad=(0.1,) * (n - 1), actual_rad=(0.0,) * (n - 1))
    data = encode(short)  # consistent in itself: fine without a robot
    for call in (lambda: encode(short, robot), lambda: decode(data, JointState, robot),
                 lambda: decode_untrusted(data, JointState, robot=robot)):
        with pytest.raises(MessageError) as info:
            call()
        assert {p.field for p in info.value.problems} == {"target_rad", "actual_rad"}
        assert all(p.value == n - 1 and f"must be {n}" in p.problem
                   for p in info.value.problems)


def test_every_command_name_crosses_the_wire():
    assert COMMANDS == ("start", "pause", "resume", "stop", "estop", "reset", "deactivate",
                        "gait")
    for c in COMMANDS:
        extra = {"gait": "tip", "param": 1.0} if c == "gait" else {}
        assert decode(encode(Command(cmd=c, **extra)), Command).cmd == c


def test_nested_loop_stats_problems_are_dotted():
    raw = json.loads(encode(EXAMPLES[2]))
    raw["loop"]["overruns"] = -1
    raw["loop"]["cycles"] = "many"
    with pytest.raises(MessageError) as info:
        decode(json.dumps(raw), Status)
    assert {p.field for p in info.value.problems} == {"loop.overruns", "loop.cycles"}


@pytest.mark.parametrize("raw, fields", [
    ({"cmd": "gait"}, {"gait", "param"}),
    ({"cmd": "gait", "gait": "tip"}, {"param"}),
    ({"cmd": "start", "gait": "tip", "param": 1.0}, {"gait", "param"}),
    ({"cmd": "jump"}, {"cmd"}),
    ({"cmd": "gait", "gait": "slither", "param": 1.0}, {"gait"}),
])
def test_command_rules(raw, fields):
    with pytest.raises(MessageError) as info:
        decode(json.dumps(raw), Command)
    assert {p.field for p in info.value.problems} == fields


@pytest.mark.parametrize("data", [b"", b"not json", b"[1, 2]", b'{"t_s": 1', b"\xff\xfe"])
def test_garbage_is_a_project_error(data):
    with pytest.raises(MessageError) as info:
        decode(data, Pose)
    assert info.value.problems and info.value.problems[0].field == "$"


def test_encode_refuses_what_decode_would_refuse():
    nan = Status(t_s=math.nan, state="active", loop=LoopStats(
        period_ms_mean=1.0, period_ms_max=math.inf, compute_ms_p99=0.1, overruns=0, cycles=1))
    with pytest.raises(MessageError) as info:
        encode(nan)
    assert {p.field for p in info.value.problems} == {"t_s", "loop.period_ms_max"}
    with pytest.raises(MessageError):
        encode(Command(cmd="stop", param=2.0))


def test_messages_are_frozen():
    pose = EXAMPLES[0]
    with pytest.raises(AttributeError):
        pose.x_mm = 0.0  # type: ignore[attr-defined]  # EXAMPLES[0] is a Pose typed as Message; frozen, on purpose


@pytest.mark.parametrize("name", sorted(MESSAGE_TYPES))
def test_json_schema_is_self_contained(name):
    schema = json_schema(MESSAGE_TYPES[name])
    assert schema["type"] == "object" and schema["title"] == name
    for ref in (v for k, v in _walk(schema) if k == "$ref"):
        assert ref == "#" or ref.split("/")[-1] in schema.get("$defs", {}), ref
    # what the daemon is sent refuses unknown fields; what it publishes admits them
    assert (schema.get("additionalProperties") is False) == (name in ("Command", "Pose"))
    assert "schema" in schema["properties"]


def _walk(node):
    if isinstance(node, dict):
        for k, v in node.items():
            yield k, v
            yield from _walk(v)
    elif isinstance(node, list):
        for v in node:
            yield from _walk(v)
