"""The daemon: the controller on the Zenoh bus, with everything it hears and says logged.

:class:`Daemon` is glue and nothing else. It is handed a :class:`Controller`, an open zenoh
session, a recorder (or None) and a clock (for stamping what arrives between cycles: the
pose's age is measured on the daemon's clock, not the sender's). It declares, under
``snake/<robot>/``:

- ``pose`` subscriber → :meth:`Controller.on_pose`; malformed samples counted, not raised;
- ``plan`` queryable → validate → ``accepted`` (replaces the running plan at the next gait
  cycle boundary) or ``rejected`` with every reason; the motion goes on either way;
- ``cmd`` queryable → start, pause, resume, stop, estop, reset, deactivate, gait;
- ``status`` (10 Hz) and ``joints`` (every cycle) publishers, and a liveliness token.

:meth:`step` is one control cycle plus its publications and log records. Handlers run on
zenoh's threads; the controller's lock makes each command whole between two cycles.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from drivers import messages as m
from drivers.zenoh_bus import declare_alive, declare_publisher, keys, serve, subscribe
from firmware_host.controller import Controller, CycleRecord
from gaits.chain import Base, forward_kinematics
from gaits.errors import SnakectlError
from planner.errors import PlanValidationError


@dataclass(frozen=True)
class DaemonSettings:
    """Publication rates. ``status_period_s`` 0.1 s: ten status updates a second are plenty
    for a console and a supervisor; the body picture in the log at the same rate.

    ``pose_direct``: hand each pose to the controller on the thread that delivers it
    (:func:`drivers.zenoh_bus.subscribe`, ``direct``) instead of a zenoh thread of its own.
    For a simulator that publishes poses on the daemon's own session in lockstep: the pose
    is in before its put returns. Off on a robot (it would run on zenoh's network thread).
    """

    status_period_s: float = 0.1
    body_period_s: float = 0.1
    pose_direct: bool = False


class Daemon:
    """The controller on the bus (see the module doc)."""

    def __init__(self, controller: Controller, session: object, recorder: object | None,
                 clock: Callable[[], float], loop_stats: Callable[[], dict[str, float]],
                 settings: DaemonSettings | None = None) -> None:
        self.controller = controller
        self.session = session
        self.recorder = recorder
        self.clock = clock
        self.loop_stats = loop_stats
        self.settings = settings or DaemonSettings()
        self.robot = controller.robot
        self.keys = keys(self.robot.name)
        self._next_status = -math.inf
        self._next_body = -math.inf
        self._pose_seq = 0
        self.last: CycleRecord | None = None
        self._declared: list[object] = []

    # ------------------------------------------------------------------ set-up
    def open(self) -> Daemon:
        s = self.session
        k = self.keys
        self._pose_sub = subscribe(s, k.pose, m.Pose, self._on_pose,
                                   direct=self.settings.pose_direct)
        self._plan_srv = serve(s, k.plan, self._on_plan)
        self._cmd_srv = serve(s, k.cmd, self._on_cmd)
        self._status_pub = declare_publisher(s, k.status, m.Status)
        self._joints_pub = declare_publisher(s, k.joints, m.JointState)
        self._alive = declare_alive(s, self.robot.name)
        self._declared = [self._pose_sub, self._plan_srv, self._cmd_srv, self._status_pub,
                          self._joints_pub]
        return self

    def close(self) -> None:
        """Undeclare everything (the session and the recorder belong to the caller)."""
        for d in self._declared:
            try:
                d.close()  # type: ignore[attr-defined]
            except Exception:
                pass
        try:
            self._alive.undeclare()
        except Exception:
            pass
        self._declared = []

    @property
    def malformed_poses(self) -> int:
        return self._pose_sub.malformed

    # ------------------------------------------------------------------ the cycle
    def step(self, t_s: float) -> CycleRecord:
        rec = self.controller.cycle(t_s)
        self.last = rec
        joints = m.JointState(t_s=max(t_s, 0.0), target_rad=_joints(rec.targets_rad),
                              actual_rad=_joints(rec.actual_rad))
        self._joints_pub.put(joints)
        ns = _ns(t_s)
        self._log(ns, joints)
        if t_s >= self._next_status:
            self._next_status = t_s + self.settings.status_period_s
            status = self.status(t_s)
            self._status_pub.put(status)
            self._log(ns, status)
        if self.recorder is not None and t_s >= self._next_body:
            self._next_body = t_s + self.settings.body_period_s
            pose = self.controller.pose or (0.0, 0.0, 0.0)
            chain = forward_kinematics(np.clip(rec.actual_rad, -np.pi, np.pi), self.robot,
                                       Base((pose[0], pose[1], 0.0), math.radians(pose[2])))
            self.recorder.body(ns, chain.points_mm)  # type: ignore[attr-defined]
        if self.recorder is not None:
            self.recorder.maybe_flush(ns)  # type: ignore[attr-defined]
        return rec

    def status(self, t_s: float) -> m.Status:
        rec = self.last
        st = self.loop_stats()
        loop = m.LoopStats(period_ms_mean=float(st.get("period_ms_mean", 0.0)),
                           period_ms_max=float(st.get("period_ms_max", 0.0)),
                           compute_ms_p99=float(st.get("compute_ms_p99", 0.0)),
                           overruns=int(st.get("overruns", 0)), cycles=int(st.get("cycles", 0)))
        gait = rec.gait if rec is not None else None
        return m.Status(t_s=max(t_s, 0.0), state=self.controller.state.value, gait=gait,
                        param=rec.param if gait else None,
                        plan_id=None if rec is None or rec.plan_id is None else str(rec.plan_id),
                        waypoint=rec.waypoint if rec is not None and rec.plan_id else None,
                        faults=tuple(f[:4096] for f in self.controller.faults[-256:]),
                        loop=loop)

    # ------------------------------------------------------------------ handlers
    def _on_pose(self, pose: m.Pose) -> None:
        t = self.clock()
        self.controller.on_pose((pose.x_mm, pose.y_mm, pose.theta_deg), t)
        self._log(_ns(t), pose)

    def _on_plan(self, payload: bytes) -> bytes:
        t = self.clock()
        if self.recorder is not None:
            self.recorder.plan(_ns(t), payload)  # type: ignore[attr-defined]
        try:
            pid, plan = self.controller.upload(payload, t)
            reply = m.PlanReply(accepted=True, plan_id=str(pid), waypoints=len(plan.waypoints))
            if self.recorder is not None:
                path = [(w.x_mm, w.y_mm, 0.0) for w in plan.waypoints]
                self.recorder.plan_path(_ns(t), path, plan_id=str(pid))  # type: ignore[attr-defined]
        except PlanValidationError as exc:
            self.controller.rejected_plans += 1
            reply = m.PlanReply(accepted=False, reasons=tuple(_problems(exc.reasons)))
        except SnakectlError as exc:
            self.controller.rejected_plans += 1
            reply = m.PlanReply(accepted=False, reasons=(
                m.Problem(field="plan", value=None, problem=str(exc)[:4096]),))
        self._log(_ns(t), reply)
        return m.encode(reply)

    def _on_cmd(self, payload: bytes) -> bytes:
        t = self.clock()
        try:
            cmd = m.decode(payload, m.Command)
        except m.MessageError as exc:
            reply = m.CommandReply(ok=False, state=self.controller.state.value,
                                   error=str(exc)[:4096])
        else:
            self._log(_ns(t), cmd)
            try:
                state = self.controller.command(cmd.cmd, t, cmd.gait, cmd.param)
                reply = m.CommandReply(ok=True, state=state)
            except SnakectlError as exc:
                reply = m.CommandReply(ok=False, state=self.controller.state.value,
                                       error=str(exc)[:4096])
        self._log(_ns(t), reply)
        return m.encode(reply)

    # ------------------------------------------------------------------ log
    def _log(self, ns: int, msg: m.Message) -> None:
        if self.recorder is not None:
            self.recorder.write(ns, msg)  # type: ignore[attr-defined]


def _ns(t_s: float) -> int:
    return max(round(t_s * 1e9), 0)


def _joints(q: np.ndarray) -> tuple[float, ...]:
    """Joint angles for the wire (within ±π there by contract; the limits are ±π/2): NaN
    as 0, the rest clipped to ±π (what ``np.clip(np.nan_to_num(q), -π, π)`` gives, in plain
    Python: for 12 values a tenth of the time, every cycle)."""
    pi = math.pi
    return tuple(0.0 if v != v else min(max(v, -pi), pi) for v in np.asarray(q).tolist())


def _problems(reasons: list[str]) -> list[m.Problem]:
    """The planner's ``field: value: rule`` reasons as wire problems."""
    out = []
    for r in reasons[:10000]:
        parts = r.split(": ", 2)
        if len(parts) == 3:
            out.append(m.Problem(field=parts[0][:256], value=parts[1][:256],
                                 problem=parts[2][:4096]))
        else:
            out.append(m.Problem(field="plan", value=None, problem=r[:4096]))
    return out
