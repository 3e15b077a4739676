"""Foxglove's message types used by the log, in their JSON encoding (positions in metres).

``foxglove.PoseInFrame`` for the robot's pose and ``foxglove.SceneUpdate`` with a
``LINE_STRIP`` entity for the body (its 14 chain points) and for a plan path. :data:`SCHEMAS`
holds their JSON Schemas (the fields of Foxglove's published types that these messages use;
primitives not used here are typed as plain arrays and always written empty).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from drivers import messages as m

__all__ = ["SCHEMAS", "pose_in_frame", "scene_update"]

_NS = 1_000_000_000




def _obj(title: str, props: dict[str, Any], description: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"title": title, "type": "object", "properties": props}
    if description:
        out["description"] = description
    return out


def _numbers(title: str, names: str) -> dict[str, Any]:
    return _obj(title, {n: {"type": "number"} for n in names})


_TIME = {"type": "object", "title": "time", "properties": {
    "sec": {"type": "integer", "minimum": 0},
    "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}}
_DURATION = {"type": "object", "title": "duration", "properties": {
    "sec": {"type": "integer"}, "nsec": {"type": "integer", "minimum": 0,
                                         "maximum": 999_999_999}}}
_POSE = _obj("foxglove.Pose", {"position": _numbers("foxglove.Vector3", "xyz"),
                               "orientation": _numbers("foxglove.Quaternion", "xyzw")})
_COLOR = _numbers("foxglove.Color", "rgba")
_LINE = _obj("foxglove.LinePrimitive", {
    "type": {"title": "foxglove.LineType",
             "oneOf": [{"title": "LINE_STRIP", "const": 0}, {"title": "LINE_LOOP", "const": 1},
                       {"title": "LINE_LIST", "const": 2}]},
    "pose": _POSE,
    "thickness": {"type": "number"},
    "scale_invariant": {"type": "boolean"},
    "points": {"type": "array", "items": _numbers("foxglove.Point3", "xyz")},
    "color": _COLOR,
    "colors": {"type": "array", "items": _COLOR},
    "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}},
})
_ENTITY = _obj("foxglove.SceneEntity", {
    "timestamp": _TIME, "frame_id": {"type": "string"}, "id": {"type": "string"},
    "lifetime": _DURATION, "frame_locked": {"type": "boolean"},
    "metadata": {"type": "array", "items": _obj("foxglove.KeyValuePair", {
        "key": {"type": "string"}, "value": {"type": "string"}})},
    "lines": {"type": "array", "items": _LINE},
    # primitives this log does not use: always empty arrays here
    **{k: {"type": "array"} for k in ("arrows", "cubes", "spheres", "cylinders", "triangles",
                                      "texts", "models")},
})
SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": _obj("foxglove.PoseInFrame", {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
        "A timestamped pose for an object or reference frame in 3D space"),
    "foxglove.SceneUpdate": _obj("foxglove.SceneUpdate", {
        "deletions": {"type": "array", "items": _obj("foxglove.SceneEntityDeletion", {
            "timestamp": _TIME, "type": {"type": "integer", "enum": [0, 1]},
            "id": {"type": "string"}})},
        "entities": {"type": "array", "items": _ENTITY}},
        "An update to the entities displayed in a 3D scene"),
}


def _stamp(log_time_ns: int) -> dict[str, int]:
    return {"sec": log_time_ns // _NS, "nsec": log_time_ns % _NS}


def pose_in_frame(log_time_ns: int, pose: m.Pose) -> dict[str, Any]:
    """A ``foxglove.PoseInFrame``: the planar pose at z = 0, heading ``theta_deg`` as a
    rotation about z; stamped with the log time."""
    half = math.radians(pose.theta_deg) / 2.0
    return {"timestamp": _stamp(log_time_ns), "frame_id": pose.frame,
            "pose": {"position": {"x": pose.x_mm / 1000.0, "y": pose.y_mm / 1000.0, "z": 0.0},
                     "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(half),
                                     "w": math.cos(half)}}}


def scene_update(log_time_ns: int, frame_id: str, entity_id: str, pts_m: np.ndarray,
                 color: tuple[float, float, float, float], thickness: float) -> dict[str, Any]:
    """A ``foxglove.SceneUpdate`` with one entity ``entity_id`` holding one line strip through
    ``pts_m`` (N × 3, metres); it replaces the entity of the same id on the same topic."""
    identity = {"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
    line = {"type": 0, "pose": identity, "thickness": thickness, "scale_invariant": False,
            "points": [{"x": x, "y": y, "z": z} for x, y, z in pts_m.tolist()],
            "color": dict(zip("rgba", color, strict=True)), "colors": [], "indices": []}
    entity = {"timestamp": _stamp(log_time_ns), "frame_id": frame_id, "id": entity_id,
              "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": False, "metadata": [],
              "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [line],
              "triangles": [], "texts": [], "models": []}
    return {"deletions": [], "entities": [entity]}


