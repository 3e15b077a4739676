"""ROS 2 messages in CDR, and their RIHS01 type hashes, without ROS 2.

Two message types, as ROS 2 serializes them (XCDR1, little endian, the 4-byte
encapsulation header ``00 01 00 00`` first; every primitive aligned to its size from the
first byte after that header; a string is a uint32 length counting its NUL, the bytes, the
NUL; a sequence is a uint32 count and its elements):

- ``geometry_msgs/msg/PoseStamped``: header (stamp sec int32, nanosec uint32, frame_id),
  pose (position x, y, z; orientation x, y, z, w: float64);
- ``sensor_msgs/msg/JointState``: header, name string[], position, velocity, effort float64[].

:func:`type_hash` computes each type's hash as REP 2011 defines it (``RIHS01_`` + the SHA-256
of the type description — the type and every type it refers to, sorted by name, default
values left out — written as JSON with ``", "`` and ``": "`` separators), from the field
lists below, which are those of the ROS 2 message definitions (Iron and later; unchanged in
Jazzy). The key expressions and the attachment that ROS 2's Zenoh middleware expects around
these payloads are :mod:`drivers.ros2_zenoh`.

Units are ROS's: metres, radians, seconds and nanoseconds since the Unix epoch.
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
from collections.abc import Sequence
from functools import cache

POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
JOINT_STATE = "sensor_msgs/msg/JointState"

#: the encapsulation header of little-endian plain CDR (XCDR1), as rmw implementations write it
CDR_LE = b"\x00\x01\x00\x00"

# type ids of type_description_interfaces/msg/FieldType (REP 2011)
_NESTED, _INT32, _UINT32, _FLOAT64, _STRING = 1, 6, 7, 11, 17
_UNBOUNDED_SEQUENCE = 144  # added to an element's type id

#: each type's fields in order: (name, type id, nested type name or "")
_FIELDS: dict[str, tuple[tuple[str, int, str], ...]] = {
    "builtin_interfaces/msg/Time": (("sec", _INT32, ""), ("nanosec", _UINT32, "")),
    "std_msgs/msg/Header": (("stamp", _NESTED, "builtin_interfaces/msg/Time"),
                            ("frame_id", _STRING, "")),
    "geometry_msgs/msg/Point": tuple((c, _FLOAT64, "") for c in "xyz"),
    "geometry_msgs/msg/Quaternion": tuple((c, _FLOAT64, "") for c in "xyzw"),
    "geometry_msgs/msg/Pose": (("position", _NESTED, "geometry_msgs/msg/Point"),
                               ("orientation", _NESTED, "geometry_msgs/msg/Quaternion")),
    POSE_STAMPED: (("header", _NESTED, "std_msgs/msg/Header"),
                   ("pose", _NESTED, "geometry_msgs/msg/Pose")),
    JOINT_STATE: (("header", _NESTED, "std_msgs/msg/Header"),
                  ("name", _STRING + _UNBOUNDED_SEQUENCE, ""),
                  ("position", _FLOAT64 + _UNBOUNDED_SEQUENCE, ""),
                  ("velocity", _FLOAT64 + _UNBOUNDED_SEQUENCE, ""),
                  ("effort", _FLOAT64 + _UNBOUNDED_SEQUENCE, "")),
}


class CdrError(ValueError):
    """A value CDR cannot carry (a time out of int32 seconds, a non-finite stamp)."""


def _description(type_name: str) -> dict[str, object]:
    return {"type_name": type_name,
            "fields": [{"name": n, "type": {"type_id": t, "capacity": 0, "string_capacity": 0,
                                            "nested_type_name": nested}}
                       for n, t, nested in _FIELDS[type_name]]}


def _referenced(type_name: str, seen: set[str]) -> set[str]:
    for _, _, nested in _FIELDS[type_name]:
        if nested and nested not in seen:
            seen.add(nested)
            _referenced(nested, seen)
    return seen


def type_description_json(type_name: str) -> str:
    """The hashable type description of REP 2011 (what :func:`type_hash` hashes)."""
    doc = {"type_description": _description(type_name),
           "referenced_type_descriptions": [_description(r) for r in
                                            sorted(_referenced(type_name, set()))]}
    return json.dumps(doc, ensure_ascii=True, separators=(", ", ": "))


@cache
def type_hash(type_name: str) -> str:
    """``RIHS01_<sha256>`` of ``type_name`` (one of :data:`POSE_STAMPED`, :data:`JOINT_STATE`
    or a type they use)."""
    return "RIHS01_" + hashlib.sha256(type_description_json(type_name).encode()).hexdigest()


def dds_type_name(type_name: str) -> str:
    """The DDS name of a ROS type: ``geometry_msgs/msg/PoseStamped`` →
    ``geometry_msgs::msg::dds_::PoseStamped_``."""
    package, kind, name = type_name.split("/")
    return f"{package}::{kind}::dds_::{name}_"


class _Writer:
    """CDR little endian, aligned from the first byte after the encapsulation header."""

    def __init__(self) -> None:
        self.buf = bytearray(CDR_LE)

    def _align(self, n: int) -> None:
        self.buf.extend(b"\x00" * (-(len(self.buf) - 4) % n))

    def u32(self, v: int) -> None:
        self._align(4)
        self.buf += struct.pack("<I", v)

    def i32(self, v: int) -> None:
        self._align(4)
        self.buf += struct.pack("<i", v)

    def f64s(self, values: Sequence[float]) -> None:
        self._align(8)
        self.buf += struct.pack(f"<{len(values)}d", *values)

    def string(self, s: str) -> None:
        data = s.encode("utf-8")
        self.u32(len(data) + 1)
        self.buf += data + b"\x00"

    def f64_seq(self, values: Sequence[float]) -> None:
        self.u32(len(values))
        if values:
            self.f64s(values)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        sec, nanosec = stamp(stamp_ns)
        self.i32(sec)
        self.u32(nanosec)
        self.string(frame_id)


def stamp(stamp_ns: int) -> tuple[int, int]:
    """``builtin_interfaces/Time`` of a time in ns since the epoch: (sec, nanosec), nanosec
    in [0, 1e9) (so -1.7 s is (-2, 300000000), as ROS writes it).

    Raises:
        CdrError: the seconds do not fit int32.
    """
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    if not -(2**31) <= sec < 2**31:
        raise CdrError(f"stamp {stamp_ns} ns: seconds {sec} do not fit int32")
    return sec, nanosec


def pose_stamped(stamp_ns: int, frame_id: str, position_m: Sequence[float],
                 orientation_xyzw: Sequence[float]) -> bytes:
    """A ``geometry_msgs/msg/PoseStamped`` in CDR."""
    w = _Writer()
    w.header(stamp_ns, frame_id)
    w.f64s([float(v) for v in (*position_m, *orientation_xyzw)])
    return bytes(w.buf)


def planar_pose_stamped(stamp_ns: int, frame_id: str, x_mm: float, y_mm: float,
                        theta_deg: float) -> bytes:
    """The robot's planar pose (mm, degrees about z) as a PoseStamped (m, quaternion)."""
    half = math.radians(theta_deg) / 2.0
    return pose_stamped(stamp_ns, frame_id, (x_mm / 1000.0, y_mm / 1000.0, 0.0),
                        (0.0, 0.0, math.sin(half), math.cos(half)))


def joint_state(stamp_ns: int, frame_id: str, names: Sequence[str],
                position: Sequence[float], velocity: Sequence[float] = (),
                effort: Sequence[float] = ()) -> bytes:
    """A ``sensor_msgs/msg/JointState`` in CDR (empty velocity/effort: not measured)."""
    w = _Writer()
    w.header(stamp_ns, frame_id)
    w.u32(len(names))
    for n in names:
        w.string(n)
    for values in (position, velocity, effort):
        w.f64_seq([float(v) for v in values])
    return bytes(w.buf)
