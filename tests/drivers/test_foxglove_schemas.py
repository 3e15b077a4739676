"""The foxglove.* channels use Foxglove's schemas, and every message validates against them.

Two of Foxglove's own artefacts meet here: the JSON Schemas the log carries
(``drivers/foxglove_schemas/``, from ``@foxglove/schemas``) and the protobuf schemas the
installed ``foxglove-sdk`` package ships (``foxglove.messages.X.get_schema()``, read with
``google.protobuf``). They are checked against each other field by field — names, types,
enum values and which fields are required (Foxglove's JSON Schemas require every field
that is not optional) — so the log's schemas are the SDK's types, not a hand-written
approximation. Then every logged foxglove.* message validates against them, and what
Foxglove's schemas refuse (an empty PoseInFrame) is refused.
"""

from __future__ import annotations

import json
import re

import foxglove.messages as fm
import jsonschema
import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool
from google.protobuf.descriptor import FieldDescriptor as F

from drivers import foxglove as fox
from drivers import messages as m
from drivers.recorder import BODY_POINTS, TOPICS, Recorder, read_log
from snakectl.config import REPO_ROOT
from tests.support.schemas import SchemaChecker

# protobuf scalar types → the JSON Schema types Foxglove's generator gives them
SCALARS = {F.TYPE_DOUBLE: "number", F.TYPE_FLOAT: "number", F.TYPE_STRING: "string",
           F.TYPE_BOOL: "boolean", F.TYPE_INT32: "integer", F.TYPE_UINT32: "integer",
           F.TYPE_FIXED32: "integer", F.TYPE_INT64: "integer", F.TYPE_UINT64: "integer",
           F.TYPE_BYTES: "string"}
TIME_TYPES = {"google.protobuf.Timestamp": "time", "google.protobuf.Duration": "duration"}


def sdk_message(name: str):
    """The descriptor of ``foxglove.<name>`` from the SDK's own schema (a FileDescriptorSet)."""
    schema = getattr(fm, name).get_schema()
    assert schema.encoding == "protobuf" and schema.name == f"foxglove.{name}"
    pool = descriptor_pool.DescriptorPool()
    for f in descriptor_pb2.FileDescriptorSet.FromString(schema.data).file:
        pool.Add(f)
    return pool.FindMessageTypeByName(f"foxglove.{name}")


def compare(json_schema: dict, desc, path: str) -> int:
    """Assert that ``json_schema`` describes protobuf message ``desc``; fields compared."""
    assert json_schema["type"] == "object", path
    props = json_schema["properties"]
    assert set(props) == {f.name for f in desc.fields}, path
    required = {f.name for f in desc.fields
                if not (f.has_presence and f.containing_oneof is not None
                        and f.containing_oneof.name.startswith("_"))}  # proto3 optional
    assert set(json_schema.get("required", [])) == required, path
    n = 0
    for f in desc.fields:
        p = props[f.name]
        where = f"{path}.{f.name}"
        if f.is_repeated:
            assert p["type"] == "array", where
            p = p["items"]
        if f.type == F.TYPE_MESSAGE:
            full = f.message_type.full_name
            if full in TIME_TYPES:
                assert p["title"] == TIME_TYPES[full], where
                assert set(p["properties"]) == {"sec", "nsec"}, where
            else:
                assert p["title"] == full, where
                n += compare(p, f.message_type, where)
        elif f.type == F.TYPE_ENUM:
            # named apart (protobuf nests LinePrimitive.Type, JSON says LineType): the values
            assert p["title"].startswith("foxglove.") and \
                p["title"].endswith(f.enum_type.name), where
            assert {(o["title"], o["const"]) for o in p["oneOf"]} == \
                {(v.name, v.number) for v in f.enum_type.values}, where
        else:
            assert p["type"] == SCALARS[f.type], where
        n += 1
    return n


@pytest.mark.parametrize("name", ["PoseInFrame", "SceneUpdate"])
def test_the_logs_schemas_are_the_sdks_types_field_by_field(name):
    schema = fox.SCHEMAS[f"foxglove.{name}"]
    jsonschema.Draft202012Validator.check_schema(schema)
    fields = compare(schema, sdk_message(name), name)
    assert fields >= (10 if name == "PoseInFrame" else 100)  # nested types compared too


def test_every_foxglove_channel_uses_foxglove_schemas():
    for topic, (name, schema, _) in TOPICS.items():
        if topic.startswith("/foxglove/"):
            assert name.startswith("foxglove.") and schema is fox.SCHEMAS[name]


def test_every_logged_message_validates_against_foxgloves_schema(tmp_path):
    path = tmp_path / "log.mcap"
    x = np.linspace(-400.0, 400.0, BODY_POINTS)
    with Recorder(path, fsync=False, clock_offset_ns=1_765_000_000 * 10**9) as rec:
        for i in range(20):
            t = i * 10_000_000
            rec.write(t, m.Pose(t_s=i * 0.01, x_mm=3.0 * i, y_mm=-2.0 * i,
                                theta_deg=-170.0 + 20.0 * i, seq=i))
            rec.body(t, np.column_stack([x + i, 0.1 * x, np.zeros(BODY_POINTS)]))
        rec.plan_path(0, [[0.0, 0.0], [1000.0, 500.0], [2000.0, 0.0]], plan_id="1")
    contents = read_log(path)
    counted = 0
    checker = SchemaChecker()
    for topic, _, data in contents.messages:
        name = TOPICS[topic][0]
        if name.startswith("foxglove."):
            checker.validate(json.loads(data), fox.SCHEMAS[name])
            counted += 1
    assert counted == 20 + 20 + 1


def test_a_status_with_an_estimate_draws_it_and_its_ellipse(tmp_path):
    """The estimate of a status goes to /foxglove/estimate and its 2σ ellipse to
    /foxglove/estimate/ellipse, each valid for Foxglove; the ring is the ellipse: every
    point satisfies (u/a)² + (v/b)² = 1 in the axes turned by its angle, about the mean."""
    est = m.Estimate(t_s=1.0, x_mm=1500.0, y_mm=-200.0, theta_deg=30.0, gyro_bias_deg_s=0.1,
                     cov=(100.0, 20.0, 0.0, 20.0, 25.0, 0.0, 0.0, 0.0, 1e-4),
                     ellipse_semi_major_mm=40.0, ellipse_semi_minor_mm=10.0,
                     ellipse_angle_deg=25.0, position_2sigma_mm=40.0, heading_2sigma_deg=1.1)
    status = m.Status(t_s=1.0, state="active", loop=m.LoopStats(
        period_ms_mean=10.0, period_ms_max=10.0, compute_ms_p99=1.0, overruns=0, cycles=1),
        estimate=est)
    path = tmp_path / "log.mcap"
    with Recorder(path, fsync=False) as rec:
        rec.write(0, status)
    got = {topic: json.loads(data) for topic, _, data in read_log(path).messages}
    jsonschema.validate(got["/foxglove/estimate"], fox.SCHEMAS["foxglove.PoseInFrame"])
    jsonschema.validate(got["/foxglove/estimate/ellipse"], fox.SCHEMAS["foxglove.SceneUpdate"])
    assert got["/foxglove/estimate"]["pose"]["position"]["x"] == pytest.approx(1.5)
    pts = got["/foxglove/estimate/ellipse"]["entities"][0]["lines"][0]["points"]
    xy = np.array([[p["x"], p["y"]] for p in pts]) * 1000.0 - [1500.0, -200.0]
    phi = np.radians(25.0)
    u = np.cos(phi) * xy[:, 0] + np.sin(phi) * xy[:, 1]
    v = -np.sin(phi) * xy[:, 0] + np.cos(phi) * xy[:, 1]
    np.testing.assert_allclose((u / 40.0) ** 2 + (v / 10.0) ** 2, 1.0, rtol=1e-9)
    np.testing.assert_allclose(xy[0], xy[-1], atol=1e-9)  # closed


def test_what_foxglove_refuses_is_refused():
    v = jsonschema.Draft202012Validator(fox.SCHEMAS["foxglove.PoseInFrame"])
    assert not v.is_valid({})
    pose = fox.pose_in_frame(0, m.Pose(t_s=0.0, x_mm=0.0, y_mm=0.0, theta_deg=0.0, seq=0))
    assert v.is_valid(pose)
    del pose["pose"]["orientation"]
    assert not v.is_valid(pose)


@pytest.mark.parametrize("topic, doc", [
    ("/status", {}), ("/pose", {"t_s": 0.0}), ("/joints", {"t_s": 0.0}),
    ("/cmd", {}), ("/cmd/reply", {"state": "active"}), ("/plan/reply", {}),
    ("/plan/rejected", {}), ("/plan", {}),
    ("/plan", {"version": "snakectl.plan/1", "robot": "r", "waypoints": [{"t_s": 0.0}]}),
])
def test_the_projects_own_schemas_require_their_mandatory_fields(topic, doc):
    schema = TOPICS[topic][1]
    jsonschema.Draft202012Validator.check_schema(schema)
    assert not jsonschema.Draft202012Validator(schema).is_valid(doc)


# ------------------------------------------------------------------ the layout in docs/
LAYOUT = REPO_ROOT / "docs" / "foxglove_layout.json"


def _leaves(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def _resolve(schema: dict, root: dict, path: list[str]) -> dict:
    """The sub-schema a message path's fields and indices lead to (KeyError: none)."""
    if "$ref" in schema:
        ref = schema["$ref"]
        schema = root if ref == "#" else root["$defs"][ref.rsplit("/", 1)[1]]
    if "anyOf" in schema:  # Optional[...]: the non-null branch
        [schema] = [s for s in schema["anyOf"] if s.get("type") != "null"]
        return _resolve(schema, root, path)
    if not path:
        return schema
    head, rest = path[0], path[1:]
    if head.startswith("["):
        assert schema["type"] == "array"
        return _resolve(schema["items"], root, rest)
    return _resolve(schema["properties"][head], root, rest)


def test_the_layout_shows_only_what_the_log_and_the_live_view_carry():
    layout = json.loads(LAYOUT.read_text(encoding="utf-8"))
    panels = layout["configById"]
    assert sorted(_leaves(layout["layout"])) == sorted(panels)  # every panel placed once
    three_d = next(v for k, v in panels.items() if k.startswith("3D!"))
    assert three_d["fixedFrame"] == "world"  # the frame the pose, body and plan are in
    for topic in three_d["topics"]:
        assert TOPICS[topic][0].startswith("foxglove.")
    paths = [p["value"] for v in panels.values() for p in v.get("paths", [])]
    paths += [v["topicPath"] for v in panels.values() if "topicPath" in v]
    assert len(paths) >= 5
    for p in paths:
        topic = next(t for t in sorted(TOPICS, key=len, reverse=True) if p.startswith(t))
        fields = re.findall(r"\.(\w+)|(\[\d+\])", p[len(topic):])
        schema = TOPICS[topic][1]
        try:
            _resolve(schema, schema, [a or b for a, b in fields])
        except (KeyError, ValueError) as exc:
            raise AssertionError(f"{p}: not a field of {TOPICS[topic][0]} ({exc})") from None
