"""Wire types of the planning service and of what a daemon tells it: frozen msgspec Structs
on the :class:`drivers.messages.Message` base, JSON on the wire, checked both ways by
:func:`drivers.messages.encode`, :func:`~drivers.messages.decode` and
:func:`~drivers.messages.decode_untrusted` (every problem as a
:class:`~drivers.messages.Problem`: field, value, rule).

==============================================  ==============================================
``snake/<robot>/description`` (daemon,          reply :class:`RobotDescription` (a get with
queryable)                                      no payload)
``snake/planner/request`` (service, queryable)  request :class:`PlanRequest`, reply
                                                :class:`PlanAnswer`
``snake/planner/cancel`` (service, queryable)   request :class:`CancelRequest`, reply
                                                :class:`CancelReply`
``snake/planner/progress/<request_id>``         :class:`PlanProgress`, at every step of a
(service, published)                            request
``snake/planner/progress/<request_id>/behind``  :class:`BehindReport`, when the robot of that
(service, published)                            request's plan falls behind the schedule
==============================================  ==============================================

Units are in the field names as in :mod:`drivers.messages`, and so are versions: each
payload carries ``schema``; the requests are read strictly (a newer ``schema`` or an unknown
field is refused with its reason), the answers, progress and descriptions tolerantly
(:class:`~drivers.messages.Published`: a newer service or daemon may add fields).
"""

from __future__ import annotations

import re
from typing import Annotated, Any, Literal, get_args

import msgspec

from drivers.messages import (
    Angle_deg,
    Count,
    Message,
    Name,
    Part,
    Position_mm,
    Problem,
    Published,
    Time_s,
)

__all__ = [
    "FLEET_MESSAGE_TYPES",
    "MAX_DESCRIPTION_BYTES",
    "MAX_MAP_CELLS",
    "MAX_REQUEST_BYTES",
    "PLANNER_CANCEL",
    "PLANNER_PROGRESS",
    "PLANNER_REQUEST",
    "REQUEST_STATES",
    "BehindReport",
    "CancelReply",
    "CancelRequest",
    "Goal",
    "MapDocument",
    "PlanAnswer",
    "PlanOptions",
    "PlanProgress",
    "PlanRequest",
    "RequestState",
    "RobotDescription",
    "behind_key",
    "progress_key",
]

#: the service's keys (a robot cannot be named ``planner``: its keys would be these)
PLANNER_REQUEST = "snake/planner/request"
PLANNER_CANCEL = "snake/planner/cancel"
PLANNER_PROGRESS = "snake/planner/progress"

#: a request is read only up to this size (an inline map of 1,000 × 1,000 cells fits)
MAX_REQUEST_BYTES = 1_100_000
#: the most cells an inline :class:`MapDocument` may hold
MAX_MAP_CELLS = 1_000_000
#: a robot's description with its maps is ~15 kB; a reply over this is refused unread
MAX_DESCRIPTION_BYTES = 1_000_000

#: what becomes of a request, in order (the last three are final)
RequestState = Literal["queued", "planning", "checking", "uploading", "done", "failed",
                       "cancelled"]
REQUEST_STATES: tuple[str, ...] = get_args(RequestState)

_CHUNK = r"^[A-Za-z0-9_.-]{1,64}$"
#: a request id is one key chunk: it names the progress key
RequestId = Annotated[str, msgspec.Meta(pattern=_CHUNK, description="1-64 of A-Z a-z 0-9 _ . -")]
RobotName = Annotated[str, msgspec.Meta(pattern=_CHUNK, description="the robot's bus name")]
Margin_mm = Annotated[float, msgspec.Meta(ge=0.0, le=1000.0, description="mm, 0..1000")]
Tolerance_mm = Annotated[float, msgspec.Meta(ge=1.0, le=1000.0, description="mm, 1..1000")]
Resolution_mm = Annotated[float, msgspec.Meta(ge=1.0, le=10000.0, description="mm per cell")]
Row = Annotated[str, msgspec.Meta(max_length=4096, pattern=r"^[.#]*$",
                                  description="'.' free, '#' blocked, west to east")]
Reasons = Annotated[tuple[Problem, ...], msgspec.Meta(max_length=1000)]


class Goal(Part, frozen=True, kw_only=True):
    """Where the robot is sent: a position (mm, in the map's frame) and, optionally, the
    heading it should end with (degrees; the plan ends with a turn in place to it)."""

    x_mm: Position_mm
    y_mm: Position_mm
    theta_deg: Angle_deg | None = None


class MapDocument(Part, frozen=True, kw_only=True):
    """An occupancy map sent in the request: ``rows`` from the south edge (row 0 at
    ``origin_mm``'s y) northwards, each a string of ``.`` (free) and ``#`` (blocked),
    one character a cell of ``resolution_mm``; every row as long as the first."""

    name: Name
    resolution_mm: Resolution_mm
    origin_mm: tuple[Position_mm, Position_mm] = (0.0, 0.0)
    rows: Annotated[tuple[Row, ...], msgspec.Meta(min_length=1, max_length=4096)]

    def _rules(self, robot: Any = None) -> list[Problem]:
        width = len(self.rows[0])
        out = [Problem(field=f"rows[{i}]", value=len(r),
                       problem=f"{len(r)} cells: every row must be as long as rows[0] "
                       f"({width})") for i, r in enumerate(self.rows) if len(r) != width][:10]
        if width == 0:
            out.append(Problem(field="rows[0]", value="", problem="a row needs a cell"))
        if width * len(self.rows) > MAX_MAP_CELLS:
            out.append(Problem(field="rows", value=f"{len(self.rows)} × {width}",
                               problem=f"at most {MAX_MAP_CELLS} cells"))
        return out


class PlanOptions(Part, frozen=True, kw_only=True):
    """How to plan: ``tracking_margin_mm``, ``goal_tolerance_mm`` replace the planner's
    defaults (:class:`planner.pipeline.PlannerConfig`) when given; ``upload`` false plans
    and checks without sending the plan; ``wait`` false answers at once with ``queued``
    (the outcome then comes on the progress key) instead of when the request is done."""

    tracking_margin_mm: Margin_mm | None = None
    goal_tolerance_mm: Tolerance_mm | None = None
    upload: bool = True
    wait: bool = True


class PlanRequest(Message, frozen=True, kw_only=True):
    """A request on ``snake/planner/request``: plan ``robot`` from its current pose to
    ``goal`` on ``map`` (the name of a map the service was started with, or a
    :class:`MapDocument`; None: the service's default map). ``request_id`` names the
    request for its progress and its cancellation (the service makes one when it is
    not given)."""

    request_id: RequestId | None = None
    robot: RobotName
    goal: Goal
    map: Name | MapDocument | None = None
    options: PlanOptions = PlanOptions()

    def _rules(self, robot: Any = None) -> list[Problem]:
        if self.robot == "planner":
            return [Problem(field="robot", value=self.robot,
                            problem="'planner' names the service's keys, not a robot")]
        if isinstance(self.map, MapDocument):  # a nested struct's own rules
            return [Problem(field="map." + p.field, value=p.value, problem=p.problem)
                    for p in self.map._rules()]
        return []


class PlanAnswer(Published, frozen=True, kw_only=True):
    """The reply to a :class:`PlanRequest`: ``accepted`` when the plan was made, checked and
    stored by the robot's daemon (``plan_id``, its ``duration_s`` and ``waypoints``;
    ``upload`` false: made and checked); else every reason. ``state`` is the request's
    (``queued`` for an answer given at once, ``wait`` false); ``planning_s`` the wall time
    the worker took."""

    request_id: RequestId | None = None
    robot: Name | None = None
    state: RequestState
    accepted: bool
    plan_id: Name | None = None
    duration_s: Time_s | None = None
    waypoints: Count = 0
    planning_s: Time_s | None = None
    reasons: Reasons = ()
    #: the wait the fleet's schedule put at the plan's start (a ``hold`` waypoint), s
    wait_s: Time_s | None = None


class BehindReport(Published, frozen=True, kw_only=True):
    """A robot further from where the fleet's schedule has it than the allowance, published
    on ``snake/planner/progress/<request_id>/behind`` (the request whose plan it runs):
    how far (``distance_mm``) and how late (``lag_s``), the pose it was expected at and
    the one its status gave, on the service's wall clock ``t_s``; ``held``: the robots
    whose plans were held for it (each sent the rest of its plan with a wait first),
    ``not_held``: those no wait cleared, with the reason."""

    request_id: RequestId
    robot: Name
    t_s: Time_s
    distance_mm: Annotated[float, msgspec.Meta(ge=0.0)]
    lag_s: Time_s
    allowance_mm: Annotated[float, msgspec.Meta(ge=0.0)]
    expected: tuple[Position_mm, Position_mm, Angle_deg]
    pose: tuple[Position_mm, Position_mm, Angle_deg]
    held: Annotated[tuple[Name, ...], msgspec.Meta(max_length=1000)] = ()
    not_held: Reasons = ()


class PlanProgress(Published, frozen=True, kw_only=True):
    """One step of a request, published on ``snake/planner/progress/<request_id>``:
    ``state`` with the service's wall clock ``t_s`` (Unix seconds); the final one
    (``done``, ``failed``, ``cancelled``) carries what :class:`PlanAnswer` does."""

    request_id: RequestId
    robot: Name
    state: RequestState
    t_s: Time_s
    plan_id: Name | None = None
    duration_s: Time_s | None = None
    reasons: Reasons = ()


class CancelRequest(Message, frozen=True, kw_only=True):
    """A request on ``snake/planner/cancel``: stop ``request_id``; its plan, whenever its
    worker finishes, is not uploaded."""

    request_id: RequestId


class CancelReply(Published, frozen=True, kw_only=True):
    """``cancelled`` when the request was still running (now ``cancelled``); else why not
    (unknown, or already final: ``state`` says which)."""

    request_id: RequestId
    cancelled: bool
    state: RequestState | None = None
    reasons: Reasons = ()


class RobotDescription(Published, frozen=True, kw_only=True):
    """What a daemon answers on ``snake/<robot>/description``: its robot description
    (``description``, the mapping of the TOML file: :func:`gaits.robot.robot_to_mapping`),
    the control-to-action maps it tracks with (``maps``, ``snakectl.control_to_action_maps/1``)
    and the caps its plan intake applies, so a planner can plan and check as it will."""

    robot: RobotName
    description: Annotated[dict[str, Any], msgspec.Meta(max_length=64)]
    maps: Annotated[dict[str, Any], msgspec.Meta(max_length=16)]
    plan_max_bytes: Count
    plan_max_waypoints: Count

    def _rules(self, robot: Any = None) -> list[Problem]:
        named = self.description.get("name")
        if named != self.robot:
            return [Problem(field="description.name", value=named if isinstance(named, str)
                            else None, problem=f"must be the robot's name {self.robot!r}")]
        return []


FLEET_MESSAGE_TYPES: dict[str, type[Message]] = {
    t.__name__: t for t in (PlanRequest, PlanAnswer, PlanProgress, CancelRequest, CancelReply,
                            RobotDescription, BehindReport)
}


def progress_key(request_id: str) -> str:
    """``snake/planner/progress/<request_id>``."""
    if not re.match(_CHUNK, request_id):
        raise ValueError(f"request id {request_id!r}: must be one key chunk")
    return f"{PLANNER_PROGRESS}/{request_id}"


def behind_key(request_id: str) -> str:
    """``snake/planner/progress/<request_id>/behind``."""
    return progress_key(request_id) + "/behind"
