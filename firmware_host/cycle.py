"""What the control cycle takes and gives: its settings, its requests and their answers,
and the record of each cycle (the types :class:`firmware_host.controller.Controller` and
its callers share)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from firmware_host.lifecycle import LifecycleState as State
from gaits.errors import check_range
from gaits.names import Gait
from planner.onboard import OnboardConfig
from planner.plan import Plan
from planner.tracker import TrackerGains


class CycleMode(StrEnum):
    """What the cycle did with the joints (the ``mode`` of a :class:`CycleRecord`)."""

    IDLE = "idle"  # active, nothing to run: holding
    PLAN = "plan"  # tracking a plan
    DIRECT = "direct"  # a gait commanded directly, the operator heard from
    PAUSED = "paused"
    NO_POSE = "no_pose"  # a plan waits for a confirmed estimate (no fix yet, or one only)
    UNCERTAIN = "uncertain"  # a plan waits: the estimate's 2σ is beyond its bound
    WAIT = "wait"  # a plan's hold waypoint: joints held, the gait frozen, the plan's clock on
    OPERATOR_LOST = "operator_lost"  # a direct gait whose operator fell silent: held
    DONE = "done"  # the plan reached its last waypoint
    HOLDING = "holding"  # not active (or drives not enabled): the bus holds the joints


#: modes in which the gait's clock runs
RUNNING_MODES = frozenset({CycleMode.PLAN, CycleMode.DIRECT})


@dataclass(frozen=True)
class ControllerConfig:
    """Settings of the cycle, with the reasons for the defaults.

    - ``position_bound_mm`` = 60 mm and ``heading_bound_deg`` = 8.5°: a plan's gait pauses
      when the estimate's position 2σ (the ellipse's major semi-axis) or its heading 2σ
      exceeds them, and goes on when a fix brings them back. 60 mm is the clearance the
      planner keeps for tracking errors where there is room
      (:attr:`planner.pipeline.PlannerConfig.tracking_margin_mm`): at 2σ the body stays
      inside it 95 % of the time. 8.5° = atan(60 mm / 400 mm): a heading error that swings
      the body's ends (half its 800 mm length from the middle link) by that clearance.
    - ``blend_s`` = 0.5 s: a tenth of a Turn-in-Place cycle to move into a new gait.
    - ``operator_timeout_s`` = 0.5 s: a direct gait is teleoperation; a console that
      repeats its command every 0.1–0.2 s keeps it alive, one that dies stops the robot
      within half a second (as a joystick deadman).
    - ``enable_timeout_s`` = 3 s: drives walk to operation enabled in a few cycles; one that
      has not in 3 s is not going to, and ``start`` is answered with the nodes that did not.
    - ``estimate``: the onboard estimate's own settings (:class:`planner.onboard.OnboardConfig`:
      the fixes' latency and σ, the odometry, the re-start rule).
    """

    rate_hz: float = 100.0
    blend_s: float = 0.5
    operator_timeout_s: float = 0.5
    enable_timeout_s: float = 3.0
    position_bound_mm: float = 60.0
    heading_bound_deg: float = 8.5
    estimate: OnboardConfig = field(default_factory=OnboardConfig)
    gains: TrackerGains = field(default_factory=TrackerGains)

    def __post_init__(self) -> None:
        check_range("rate_hz", self.rate_hz, 1.0, 1000.0, "Hz")
        check_range("operator_timeout_s", self.operator_timeout_s, 0.05, 60.0, "s")
        check_range("enable_timeout_s", self.enable_timeout_s, 0.1, 60.0, "s")
        check_range("position_bound_mm", self.position_bound_mm, 1.0, 1e4, "mm")
        check_range("heading_bound_deg", self.heading_bound_deg, 0.1, 180.0, "deg")


@dataclass(frozen=True, slots=True)
class CycleRecord:
    """What one cycle saw and did — for the log, the status and the tests."""

    t_s: float
    state: State
    mode: CycleMode
    gait: Gait | None
    param: float
    phase: float
    targets_rad: np.ndarray  # the command sent (or held)
    gait_targets_rad: np.ndarray  # what the gait asked for, before smoothing
    actual_rad: np.ndarray
    smoother: str  # track | brake | hold
    plan_id: int | None
    waypoint: int
    fault: str | None
    drive_states: tuple[str, ...] = ()  # each node's CiA 402 state, node order


@dataclass(frozen=True)
class Command:
    """A request for the cycle: one of :data:`drivers.messages.COMMANDS` (``gait`` with gait
    and param)."""

    cmd: str
    gait: str | None = None
    param: float | None = None


@dataclass(frozen=True)
class StorePlan:
    """A checked plan for the cycle to store (it answers with the plan id)."""

    plan: Plan


@dataclass(frozen=True)
class Outcome:
    """The cycle's answer: ``ok``, the state after it, why not, and for a stored plan its id."""

    ok: bool
    state: str
    error: str | None = None
    plan_id: int | None = None


