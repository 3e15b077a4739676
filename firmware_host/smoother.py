"""Jerk-limited smoothing of the 12 joint targets with Ruckig, never past the joint limits.

Every control cycle the gait engine's target (position, velocity, acceleration) is handed
to Ruckig as a moving target; Ruckig plans the time-optimal jerk-limited motion towards it
from the current commanded state, and the first cycle of that motion is what goes to the
drives. Each joint is its own problem (no synchronisation), so a joint that can follow
does, and one whose target asks too much lags — within its velocity, acceleration and jerk
limits and inside its position range.

The targets handed to Ruckig are made admissible first: positions clipped to the joint
range less a margin; velocities clipped to their limit and to what can still stop before
the position limit (√(2·a_max·room)); accelerations to what the jerk limit can ramp down
without passing the velocity limit (Ruckig refuses a target state outside the limits).
Ruckig's output is accepted only if every joint could still stop inside its position range
from the state it reaches (:meth:`JointSmoother.stop_position`); otherwise the joints
brake, which keeps that true from one cycle to the next. Target
rates that disagree with how the target positions move are not believed (the target is
taken as a point to stop at). A non-finite target, or any Ruckig error, switches to a
*brake*: Ruckig's velocity interface takes every joint to rest within the limits; if even
that fails, the last safe command is held. ``step`` never raises for bad numbers: it
returns what it did and why.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from ruckig import (
    ControlInterface,
    InputParameter,
    OutputParameter,
    Result,
    Ruckig,
    RuckigError,
    Synchronization,
)

from gaits.robot import Robot

#: targets are kept this fraction inside the velocity limit: Ruckig can fail on a target
#: moving exactly at the limit
_VELOCITY_MARGIN = 0.99
#: target rates this far from the targets' own finite difference are not believed
_RATE_TOLERANCE_RAD_S = 0.5


@dataclass(frozen=True, slots=True)
class SmootherOutput:
    """The command of one cycle and how it was obtained."""

    q_rad: np.ndarray
    qd_rad_s: np.ndarray
    qdd_rad_s2: np.ndarray
    mode: str  # "track", "brake" or "hold"
    error: str | None  # why it did not track, else None


class JointSmoother:
    """Ruckig over all joints at the control period (see module doc).

    Args:
        robot: joint limits (position, velocity, acceleration, jerk).
        period_s: the control period.
        position_margin_rad: distance kept from the position limits.
        limit_fraction: share of the velocity, acceleration and jerk limits the command may
            use; the rest is the drives' own position loop's authority to correct its lag
            (a drive asked to move at its full acceleration cannot also catch up).
    """

    def __init__(self, robot: Robot, period_s: float, position_margin_rad: float = 0.05,
                 limit_fraction: float = 0.85):
        n = robot.joint_count
        self.n = n
        self.period_s = period_s
        self._qlim = robot.position_limits_rad
        self._qmax = robot.position_limits_rad - position_margin_rad
        self._vmax = robot.velocity_limits_rad_s * limit_fraction
        self._amax = robot.acceleration_limits_rad_s2 * limit_fraction
        self._jmax = robot.jerk_limits_rad_s3 * limit_fraction
        self._otg = Ruckig(n, period_s)
        self._inp = InputParameter(n)
        self._out = OutputParameter(n)
        inp = self._inp
        inp.max_velocity = list(self._vmax)
        inp.max_acceleration = list(self._amax)
        inp.max_jerk = list(self._jmax)
        inp.max_position = list(robot.position_limits_rad)
        inp.min_position = list(-robot.position_limits_rad)
        inp.synchronization = Synchronization.No
        self.errors = 0
        self.reset(np.zeros(n))

    def reset(self, q_rad: np.ndarray) -> None:
        """Start from rest at ``q_rad`` (the drives' actual positions, at enable)."""
        q = np.clip(np.asarray(q_rad, dtype=float), -self._qmax, self._qmax)
        self._q = q.copy()
        self._last_target = q.copy()
        self._qd = np.zeros(self.n)
        self._qdd = np.zeros(self.n)
        self._set_current()

    @property
    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The last command: position, velocity, acceleration."""
        return self._q.copy(), self._qd.copy(), self._qdd.copy()

    def step(self, q_rad: np.ndarray, qd_rad_s: np.ndarray | None = None,
             qdd_rad_s2: np.ndarray | None = None) -> SmootherOutput:
        """One cycle towards the target state; ``None`` rates mean a target at rest."""
        target = np.asarray(q_rad, dtype=float)
        vel = np.zeros(self.n) if qd_rad_s is None else np.asarray(qd_rad_s, dtype=float)
        acc = np.zeros(self.n) if qdd_rad_s2 is None else np.asarray(qdd_rad_s2, dtype=float)
        if target.shape != (self.n,) or vel.shape != (self.n,) or acc.shape != (self.n,):
            return self.brake(f"target shapes {target.shape}, {vel.shape}, {acc.shape}: "
                              f"expected ({self.n},)")
        if not (np.isfinite(target).all() and np.isfinite(vel).all() and np.isfinite(acc).all()):
            k = int(np.flatnonzero(~(np.isfinite(target) & np.isfinite(vel)
                                     & np.isfinite(acc)))[0])
            return self.brake(f"target of joint {k + 1} is not finite "
                              f"(q={target[k]!r}, qd={vel[k]!r}, qdd={acc[k]!r})")
        inp = self._inp
        inp.control_interface = ControlInterface.Position
        target = np.clip(target, -self._qmax, self._qmax)
        # the rates must belong to the targets: where they disagree with how the target
        # positions actually move, the target is taken as a point to stop at (a target that
        # stands still while claiming a velocity would be reached and then run past)
        v_seen = (target - self._last_target) / self.period_s
        self._last_target = target
        odd = np.abs(vel - v_seen) > _RATE_TOLERANCE_RAD_S + 0.1 * np.abs(v_seen)
        vel = np.where(odd, 0.0, vel)
        acc = np.where(odd, 0.0, acc)
        # a target moving towards a limit must be able to stop before it: |v| ≤ √(2·a·room)
        room = np.maximum(self._qmax - target * np.sign(vel), 0.0)
        v_stop = np.sqrt(2.0 * self._amax * room) * _VELOCITY_MARGIN
        vel = np.clip(vel, -np.minimum(self._vmax * _VELOCITY_MARGIN, v_stop),
                      np.minimum(self._vmax * _VELOCITY_MARGIN, v_stop))
        acc = np.clip(acc, -self._amax, self._amax)
        # Ruckig refuses a target state reached or left at the jerk limit with a velocity
        # past the limit: an acceleration a changes the velocity by a²/(2j) while it ramps,
        # so |a| ≤ √(2j·(vmax − |v|))
        room = np.maximum(self._vmax - np.abs(vel), 0.0)
        acc = np.clip(acc, -np.sqrt(2.0 * self._jmax * room), np.sqrt(2.0 * self._jmax * room))
        inp.target_position = list(target)
        inp.target_velocity = list(vel)
        inp.target_acceleration = list(acc)
        try:
            res = self._otg.update(inp, self._out)
        except RuckigError as exc:
            return self.brake(f"ruckig: {str(exc).strip()}")
        if res not in (Result.Working, Result.Finished):
            return self.brake(f"ruckig: {res.name}")
        out = self._out
        stop = self.stop_position(np.asarray(out.new_position), np.asarray(out.new_velocity),
                                  np.asarray(out.new_acceleration))
        if np.any(np.abs(stop) > self._qlim):  # never a state that cannot stop in the range
            k = int(np.argmax(np.abs(stop) - self._qlim))
            return self.brake(f"joint {k + 1} could not stop before its limit "
                              f"(would stop at {stop[k]:.4f} rad)")
        return self._accept("track", None)

    def stop_position(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Where each joint comes to rest if it brakes now at the limits (an upper bound).

        Braking turns the acceleration from ``a`` to −a_max at the jerk limit (t₁), then
        decelerates at a_max, then ramps the deceleration out; the distance is bounded by
        |v|t₁ + a_m t₁²/2 − j t₁³/6 + v₁²/(2a_max) + v₁ a_max/(2j), a_m the acceleration
        along the motion and v₁ the speed after t₁.
        """
        amax, jmax = self._amax, self._jmax
        speed = np.abs(v)
        a_m = a * np.sign(v)
        t1 = np.maximum(a_m + amax, 0.0) / jmax
        v1 = np.maximum(speed + a_m * t1 - 0.5 * jmax * t1 * t1, 0.0)
        d = (speed * t1 + 0.5 * a_m * t1 * t1 - jmax * t1**3 / 6.0
             + v1 * v1 / (2.0 * amax) + v1 * amax / (2.0 * jmax))
        return q + np.sign(v) * np.maximum(d, 0.0)

    def brake(self, reason: str) -> SmootherOutput:
        """Bring every joint to rest within the limits (velocity interface), else hold."""
        self.errors += 1
        inp = self._inp
        inp.control_interface = ControlInterface.Velocity
        inp.target_velocity = [0.0] * self.n
        inp.target_acceleration = [0.0] * self.n
        try:
            res = self._otg.update(inp, self._out)
        except RuckigError:
            res = Result.Error
        if res in (Result.Working, Result.Finished) and np.all(
                np.abs(np.asarray(self._out.new_position)) <= self._qlim):
            return self._accept("brake", reason)  # time-optimal: the shortest stop there is
        # hold the last safe command at rest
        self._qd = np.zeros(self.n)
        self._qdd = np.zeros(self.n)
        self._set_current()
        return SmootherOutput(self._q.copy(), self._qd.copy(), self._qdd.copy(), "hold",
                              f"{reason}; braking failed ({res.name}), holding")

    def _accept(self, mode: str, error: str | None) -> SmootherOutput:
        out = self._out
        self._q = np.array(out.new_position)
        self._qd = np.array(out.new_velocity)
        self._qdd = np.array(out.new_acceleration)
        out.pass_to_input(self._inp)
        return SmootherOutput(self._q.copy(), self._qd.copy(), self._qdd.copy(), mode, error)

    def _set_current(self) -> None:
        self._inp.current_position = list(self._q)
        self._inp.current_velocity = list(self._qd)
        self._inp.current_acceleration = list(self._qdd)
