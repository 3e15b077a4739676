"""The control cycle: read(t) → update(t) → write(t), and the commands that steer it.

One :class:`Controller` owns the lifecycle, the plan store, the tracker state, the gait
engine and the smoother. It reads no clock and opens nothing: the loop hands it the time,
the daemon hands it the hardware, the tables and the maps. Commands, plan uploads and poses
arrive from other threads (Zenoh callbacks); they take the controller's lock, as does
the cycle, so each is applied whole between two cycles.

Per cycle:

1. *read*: the drives (positions, enabled, fault) and the latest pose.
2. *update*: a hardware fault moves to ``fault`` (the master has quick-stopped the other
   drives); in ``active``, the tracker turns (plan, waypoint, pose, plan time) into a gait
   and parameter, the gait engine into 12 targets with their rates, the smoother into a
   jerk-limited command within the joint limits. The gait's own clock runs only while the
   gait runs: pause, a missing pose or the end of a plan hold the joints where they are
   (the smoother brings them to rest) and freeze the gait and the plan where they were.
3. *write*: the command in ``active`` once the drives are enabled; otherwise the last
   targets are held and the bus keeps cycling (SYNC, heartbeat).

A plan accepted while another runs replaces it at the next gait-cycle boundary.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from firmware_host.hardware import Hardware, HardwareState
from firmware_host.lifecycle import Lifecycle, State, TransitionError
from firmware_host.smoother import JointSmoother, SmootherOutput
from gaits.engine import GaitCommand, GaitEngine
from gaits.errors import SnakectlError, check_range
from gaits.maps import GaitMaps
from gaits.registry import get_gait
from gaits.robot import Robot
from gaits.table import JointTable
from planner.errors import PlanValidationError
from planner.plan import Plan, decode_plan
from planner.tracker import TrackerGains, track

Pose = tuple[float, float, float]  # x_mm, y_mm, theta_deg


@dataclass(frozen=True)
class ControllerConfig:
    """Settings of the cycle, with the reasons for the defaults.

    - ``pose_timeout_s`` = 0.5 s: a motion-capture stream at 50–100 Hz that misses half a
      second is gone; Turn-in-Place moves about 3°/s, so the robot drifts ~1.5° before it
      holds.
    - ``blend_s`` = 0.5 s: a tenth of a Turn-in-Place cycle to move into a new gait.
    """

    rate_hz: float = 100.0
    pose_timeout_s: float = 0.5
    blend_s: float = 0.5
    gains: TrackerGains = field(default_factory=TrackerGains)

    def __post_init__(self) -> None:
        check_range("rate_hz", self.rate_hz, 1.0, 1000.0, "Hz")
        check_range("pose_timeout_s", self.pose_timeout_s, 0.01, 60.0, "s")


@dataclass(frozen=True, slots=True)
class CycleRecord:
    """What one cycle saw and did — for the log, the status and the tests."""

    t_s: float
    state: str
    mode: str  # idle | plan | direct | paused | no_pose | done | holding
    gait: str | None
    param: float
    phase: float
    targets_rad: np.ndarray  # the command sent (or held)
    gait_targets_rad: np.ndarray  # what the gait asked for, before smoothing
    actual_rad: np.ndarray
    smoother: str  # track | brake | hold
    plan_id: int | None
    waypoint: int
    fault: str | None


@dataclass
class _PlanRun:
    plan: Plan
    plan_id: int
    start_gait_s: float  # gait-clock time at which the plan's first waypoint time applies
    index: int = 1
    done: bool = False


class Controller:
    """The daemon's cycle and its command interface (see the module doc)."""

    def __init__(self, robot: Robot, hardware: Hardware, tables: dict[str, JointTable],
                 maps: GaitMaps, config: ControllerConfig | None = None,
                 on_event: Callable[[float, str], None] | None = None) -> None:
        self.robot = robot
        self.hardware = hardware
        self.maps = maps
        self.config = config or ControllerConfig(rate_hz=robot.control_rate_hz)
        self.period_s = 1.0 / self.config.rate_hz
        self.lifecycle = Lifecycle()
        self.engine = GaitEngine(robot, tables, blend_s=self.config.blend_s)
        self.smoother = JointSmoother(robot, self.period_s)
        self._lock = threading.RLock()
        self._on_event = on_event or (lambda t, msg: None)
        self._pose: Pose | None = None
        self._pose_t = -math.inf
        self._plan: _PlanRun | None = None
        self._pending_plan: tuple[Plan, int] | None = None
        self._next_plan_id = 1
        self._direct: GaitCommand | None = None
        self._paused = False
        self._gait_t = 0.0
        self._last_t: float | None = None
        self._was_enabled = False
        self._last_phase = 0.0
        self._last_cmd: SmootherOutput | None = None
        self.faults: list[str] = []
        self.rejected_plans = 0

    # ================================================================ commands
    def configure(self, t_s: float) -> None:
        with self._lock:
            self.lifecycle.apply("configure", t_s)

    def upload(self, payload: bytes | str, t_s: float) -> tuple[int, Plan]:
        """Validate and store a plan; returns its id and the plan.

        Raises:
            PlanValidationError: every problem, nothing stored, current motion undisturbed.
            TransitionError: the state does not take plans.
        """
        plan = decode_plan(payload)  # outside the lock: validation may take a while
        with self._lock:
            self.lifecycle.require("upload")
            if plan.robot != self.robot.name:
                raise PlanValidationError([f"robot: {plan.robot!r}: this robot is "
                                           f"{self.robot.name!r}"])
            pid = self._next_plan_id
            self._next_plan_id += 1
            self._pending_plan = (plan, pid)
            self._on_event(t_s, f"plan {pid} accepted: {len(plan.waypoints)} waypoints, "
                           f"{plan.duration_s:.1f} s")
            return pid, plan

    def command(self, cmd: str, t_s: float, gait: str | None = None,
                param: float | None = None) -> str:
        """Apply start | pause | resume | stop | estop | reset | gait; returns the new state.

        Raises:
            TransitionError, GaitParameterError, UnknownGaitError: refused, nothing changed.
        """
        with self._lock:
            lc = self.lifecycle
            if cmd == "estop":
                self.hardware.quick_stop(t_s, "e-stop commanded")
                lc.apply("estop", t_s, "e-stop commanded")
                self._stop_motion()
            elif cmd == "start":
                if lc.state is State.INACTIVE:
                    lc.apply("activate", t_s)
                    self.hardware.enable(t_s)
                    self._was_enabled = False
                elif lc.state is not State.ACTIVE:
                    raise TransitionError(f"'start' is not allowed in state {lc.state.value!r}")
                self._paused = False
            elif cmd in ("pause", "resume"):
                lc.require(cmd)
                self._paused = cmd == "pause"
            elif cmd == "stop":
                lc.require("stop")
                self._plan = None
                self._pending_plan = None
                self._direct = None
                self.engine.command(None, self._gait_t)
            elif cmd == "reset":
                lc.require("reset")
                why = self.hardware.reset(t_s)
                if why is not None:
                    raise TransitionError(f"'reset' refused: {why}")
                lc.apply("reset", t_s)
                self._stop_motion()
            elif cmd == "deactivate":
                lc.apply("deactivate", t_s)
                self.hardware.disable(t_s)
                self._stop_motion()
            elif cmd == "gait":
                lc.require("gait")
                if gait is None or param is None:
                    raise SnakectlError("a gait command needs a gait and a parameter")
                spec = get_gait(gait)
                spec.make_params(float(param), self.robot, True)  # raises on a bad parameter
                self._plan = None
                self._pending_plan = None
                self._direct = GaitCommand(spec.name, float(param))
            else:
                raise SnakectlError(f"unknown command {cmd!r}; known: start, pause, resume, "
                                    "stop, estop, reset, deactivate, gait")
            self._on_event(t_s, f"command {cmd} → {lc.state.value}")
            return lc.state.value

    def on_pose(self, pose: Pose, t_s: float) -> None:
        """A pose measurement (mm, mm, deg) received at ``t_s`` on the daemon's clock."""
        if not all(math.isfinite(v) for v in pose):
            return  # a bad pose is no pose; the timeout takes care of the rest
        with self._lock:
            self._pose = (float(pose[0]), float(pose[1]), float(pose[2]))
            self._pose_t = t_s

    def shutdown(self, t_s: float) -> None:
        with self._lock:
            if self.lifecycle.state is not State.FINALIZED:
                self.lifecycle.apply("shutdown", t_s)

    # ================================================================ the cycle
    def cycle(self, t_s: float) -> CycleRecord:
        """read → update → write at ``t_s``."""
        with self._lock:
            hw = self.hardware.read(t_s)
            record = self._update(t_s, hw)
            state = self.lifecycle.state
            if state is State.ACTIVE and hw.enabled:
                self.hardware.write(t_s, record.targets_rad)
            else:
                self.hardware.write(t_s, None)
            self._last_t = t_s
            return record

    def _update(self, t_s: float, hw: HardwareState) -> CycleRecord:
        lc = self.lifecycle
        dt = self.period_s if self._last_t is None else max(t_s - self._last_t, 0.0)
        if hw.fault and lc.state not in (State.FAULT, State.ESTOP, State.FINALIZED):
            lc.apply("fault", t_s, hw.fault)
            self.faults.append(hw.fault)
            self.hardware.quick_stop(t_s, hw.fault)
            self._stop_motion()
            self._on_event(t_s, f"fault: {hw.fault}")
        actual = np.asarray(hw.positions_rad, dtype=float)
        if lc.state is not State.ACTIVE or not hw.enabled:
            self._was_enabled = False
            return self._record(t_s, "holding", actual, actual, actual, "hold", hw)
        if not self._was_enabled:  # drives just enabled: start from where they are
            self.smoother.reset(actual)
            self._was_enabled = True

        mode = self._choose(t_s)
        running = mode in ("plan", "direct", "idle", "done")
        if running:
            self._gait_t += dt
        out = self.engine.update(self._gait_t)
        if out.phase < self._last_phase or out.gait is None:
            self._at_boundary()
        self._last_phase = out.phase
        if running:
            cmd = self.smoother.step(out.q_rad, out.qd_rad_s, out.qdd_rad_s2)
        else:  # hold where the joints are commanded now: the smoother brings them to rest
            cmd = self.smoother.step(self.smoother.state[0])
        return self._record(t_s, mode, cmd.q_rad, out.q_rad, actual, cmd.mode, hw,
                            out.gait, out.param, out.phase)

    def _choose(self, t_s: float) -> str:
        """Decide what runs this cycle and hand the gait engine its command."""
        if self._paused:
            return "paused"
        run = self._plan
        if run is None and self._pending_plan is not None and self.engine.running is None:
            self._at_boundary()
            run = self._plan
        if run is not None and not run.done:
            if t_s - self._pose_t > self.config.pose_timeout_s or self._pose is None:
                return "no_pose"
            plan_t = self._gait_t - run.start_gait_s + run.plan.waypoints[0].t_s
            tc = track(run.plan, run.index, self._pose, plan_t, self.maps, self.config.gains)
            run.index = tc.index
            if tc.done:
                run.done = True
                self.engine.command(None, self._gait_t)
                self._on_event(t_s, f"plan {run.plan_id} done at waypoint {tc.index}")
                return "done"
            self.engine.command(GaitCommand(tc.gait, _within(tc.gait, tc.param)), self._gait_t)
            return "plan"
        if self._direct is not None:
            self.engine.command(self._direct, self._gait_t)
            return "direct"
        return "done" if run is not None else "idle"

    def _at_boundary(self) -> None:
        """A gait cycle ended (or no gait runs): a waiting plan takes over now."""
        if self._pending_plan is not None:
            plan, pid = self._pending_plan
            self._pending_plan = None
            self._plan = _PlanRun(plan, pid, self._gait_t)
            self._direct = None

    def _stop_motion(self) -> None:
        self._plan = None
        self._pending_plan = None
        self._direct = None
        self._paused = False
        self.engine.command(None, self._gait_t)

    def _record(self, t_s: float, mode: str, targets: np.ndarray, gait_targets: np.ndarray,
                actual: np.ndarray, smoother: str, hw: HardwareState, gait: str | None = None,
                param: float = 0.0, phase: float = 0.0) -> CycleRecord:
        run = self._plan
        return CycleRecord(t_s, self.lifecycle.state.value, mode, gait, param, phase,
                           np.asarray(targets, dtype=float).copy(),
                           np.asarray(gait_targets, dtype=float).copy(), actual, smoother,
                           run.plan_id if run else None, run.index if run else 0, hw.fault)

    # ================================================================ status
    @property
    def state(self) -> State:
        return self.lifecycle.state

    @property
    def pose(self) -> Pose | None:
        """The latest pose (mm, mm, deg), however old."""
        return self._pose

    @property
    def pose_received_s(self) -> float:
        """When the latest pose arrived, on the daemon's clock (−inf before the first)."""
        return self._pose_t

    @property
    def plan_id(self) -> int | None:
        return self._plan.plan_id if self._plan else None


def _within(gait: str, param: float) -> float:
    """The tracker saturates at the maps' limits; keep inside the gait's own as well."""
    lim = get_gait(gait).limit
    return min(max(param, -lim), lim)
