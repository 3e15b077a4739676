"""The gait engine: gait commands in, 12 joint targets out, switching at cycle boundaries.

A pure step object the caller drives with time as an argument (like ruckig's ``update``):
``command(cmd, t)`` queues a gait and its parameter, ``update(t)`` returns the joint
targets at ``t``. A new command takes effect at the next boundary of the running gait's
cycle (Turn-in-Place is straight there, so its amplitude changes from one cycle to the
next without a jump); from the boundary the new gait starts its own cycle, and for
``blend_s`` the targets move from the old gait's boundary configuration to the new gait by
a C² smoothstep, so targets stay continuous across any switch. With no gait running the
engine holds the straight body (all angles 0); ``command(None, t)`` stops at the next
boundary and blends back to straight.

Joint targets come from precomputed :class:`~gaits.table.JointTable` s, a few tens of
microseconds per update.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from gaits.errors import SnakectlError, check_range
from gaits.registry import get_gait
from gaits.robot import Robot
from gaits.table import JointTable


class TimeError(SnakectlError, ValueError):
    """A time that is not finite or goes backwards."""


@dataclass(frozen=True, slots=True)
class GaitCommand:
    """Run ``gait`` (registry name or alias) with its control parameter ``param``."""

    gait: str
    param: float


@dataclass(frozen=True, slots=True)
class EngineOutput:
    """What the engine commands at one instant."""

    t_s: float
    q_rad: np.ndarray  # (12,)
    qd_rad_s: np.ndarray  # (12,) rate of the targets, consistent with q_rad
    qdd_rad_s2: np.ndarray  # (12,)
    gait: str | None  # None: holding the straight body
    param: float
    phase: float  # position in the running gait's cycle, [0, 1)
    cycle: int  # completed cycles of the running gait
    blending: bool


@dataclass(frozen=True, slots=True)
class _Running:
    gait: str
    param: float
    period_s: float
    start_s: float  # start of the current cycle


class GaitEngine:
    """Sequences gait commands into continuous joint targets (see module doc)."""

    def __init__(self, robot: Robot, tables: Mapping[str, JointTable], blend_s: float = 0.5):
        self._robot = robot
        self._tables = dict(tables)
        self._blend_s = check_range("blend_s", blend_s, 0.0, 10.0, "s")
        self._running: _Running | None = None
        self._cycle = 0
        self._pending: GaitCommand | None = None
        self._pending_t = -math.inf
        self._stop_pending = False
        self._blend_from = np.zeros(robot.joint_count)
        self._blend_start = -math.inf
        self._last_t = -math.inf

    @property
    def running(self) -> str | None:
        """The gait running now (None: holding the straight body)."""
        return self._running.gait if self._running else None

    # ------------------------------------------------------------------ commands
    def command(self, cmd: GaitCommand | None, t_s: float) -> None:
        """Queue ``cmd`` (None: stop) for the next cycle boundary.

        Raises:
            UnknownGaitError, GaitParameterError: the command is refused and nothing changes.
            TimeError: ``t_s`` is not finite or earlier than the last call.
        """
        self._check_time(t_s)
        self._last_t = t_s
        if cmd is None:
            self._pending, self._stop_pending = None, True
            return
        spec = get_gait(cmd.gait)
        spec.make_params(cmd.param, self._robot, True)  # raises on a bad parameter
        if spec.name not in self._tables:
            raise SnakectlError(f"no joint table for gait {spec.name!r} in this engine")
        self._pending, self._stop_pending = GaitCommand(spec.name, float(cmd.param)), False
        self._pending_t = t_s

    # ------------------------------------------------------------------ stepping
    def update(self, t_s: float) -> EngineOutput:
        """Joint targets at ``t_s`` (non-decreasing from call to call)."""
        self._check_time(t_s)
        self._last_t = t_s
        run = self._running
        if run is None:
            if self._pending is not None:  # idle: a command starts when it was given
                self._start(self._pending, self._pending_t, self._output(self._pending_t).q_rad)
                return self.update(t_s)
        elif t_s >= run.start_s + run.period_s:
            n = math.floor((t_s - run.start_s) / run.period_s)
            boundary = run.start_s + run.period_s  # the first boundary since the command
            if self._pending is not None:
                self._start(self._pending, boundary, self._table_q(run, boundary))
                if t_s >= boundary + self._running.period_s:  # type: ignore[union-attr]
                    return self.update(t_s)  # several cycles passed in one call
            elif self._stop_pending:
                self._blend_from = self._table_q(run, boundary)
                self._blend_start = boundary
                self._running, self._stop_pending, self._cycle = None, False, 0
            else:
                self._running = _Running(run.gait, run.param, run.period_s,
                                         run.start_s + n * run.period_s)
                self._cycle += n
        return self._output(t_s)

    # ------------------------------------------------------------------ internals
    def _check_time(self, t_s: float) -> None:
        if not math.isfinite(t_s):
            raise TimeError(f"time t_s = {t_s!r} is not finite")
        if t_s < self._last_t:
            raise TimeError(f"time t_s = {t_s!r} s is earlier than the last update "
                            f"({self._last_t!r} s)")

    def _start(self, cmd: GaitCommand, at_s: float, q_from: np.ndarray) -> None:
        params = get_gait(cmd.gait).make_params(cmd.param, self._robot, True)
        self._running = _Running(cmd.gait, cmd.param, float(params.period_s), at_s)
        self._pending = None
        self._cycle = 0
        self._blend_from = q_from
        self._blend_start = at_s

    def _table_q(self, run: _Running, t_s: float) -> np.ndarray:
        phase = ((t_s - run.start_s) / run.period_s) % 1.0
        return self._tables[run.gait].joint_targets(run.param, phase)

    def _output(self, t_s: float) -> EngineOutput:
        run = self._running
        n = self._robot.joint_count
        if run is None:
            q, qd, qdd = np.zeros(n), np.zeros(n), np.zeros(n)
            gait, param, phase = None, 0.0, 0.0
        else:
            phase = ((t_s - run.start_s) / run.period_s) % 1.0
            q, dq, ddq = self._tables[run.gait].joint_targets_and_rates(run.param, phase)
            qd, qdd = dq / run.period_s, ddq / run.period_s**2
            gait, param = run.gait, run.param
        blending = self._blend_s > 0 and t_s < self._blend_start + self._blend_s
        if blending:
            b = self._blend_s
            x = min(max((t_s - self._blend_start) / b, 0.0), 1.0)
            w = x * x * x * (x * (6.0 * x - 15.0) + 10.0)  # smoothstep and its derivatives
            w1 = 30.0 * x * x * (1.0 - x) ** 2 / b
            w2 = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / b**2
            d = q - self._blend_from
            q, qd, qdd = (self._blend_from + w * d, w1 * d + w * qd,
                          w2 * d + 2.0 * w1 * qd + w * qdd)
        return EngineOutput(t_s, q, qd, qdd, gait, param, phase, self._cycle, blending)
