"""The scenario runner: plan, upload over Zenoh, the daemon tracks against the simulated robot.

:func:`run_lockstep` is the whole robot in one process on a simulated clock (the default of
``snakectl scenario``), run by the lockstep harness (:class:`snakectl.lockstep.LockstepRig`:
the daemon's one assembly and the simulated robot's, stepped together): the plan is
uploaded and ``start`` sent over Zenoh on loopback by an operator session, then the rig
cycles. The CAN bus is a setting (``RunSettings.rig.daemon.can_interface``): ``lockstep`` (the
default, :mod:`drivers.lockstep_bus`) delivers every frame before its send returns;
``virtual`` (python-can's) goes through queues and notifier threads, and the rig waits for
the answers. The frames, the protocol and the run are the same on both.
The run stops when the daemon reports the plan done, at the time limit, or a second after
a fault. Faults (:class:`Fault`) are injected at simulated times and reported.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from drivers import messages as m
from firmware_host.controller import Controller
from firmware_host.cycle import CycleMode, CycleRecord
from firmware_host.lifecycle import LifecycleState as State
from gaits.maps import GaitMaps
from gaits.names import Gait
from gaits.robot import Robot
from gaits.table import JointTable
from planner.plan import Plan
from planner.world import OccupancyGrid
from sim.robot import LockstepError, SimRobot
from sim.scenario import Clearance, Sample, ScenarioResult, SeriesPoint
from snakectl.lockstep import Call, LockstepRig, RigSettings

__all__ = ["BODY_RATE_HZ", "MALFORMED_PLAN", "Fault", "RunSettings", "body_every",
           "gait_switches", "run_lockstep", "scenario_rig"]

#: a plan that fails validation, for the malformed-upload fault
MALFORMED_PLAN = b'{"version": "snakectl.plan/0", "robot": 7, "waypoints": [{"t_s": -1}]}'


@dataclass(frozen=True)
class Fault:
    """A fault injected at simulated time ``at_s``: ``pose_drop`` (no pose for ``value``
    seconds), ``kill`` (drive node ``value`` falls silent), ``bad_plan`` (a malformed plan is
    uploaded)."""

    kind: str
    at_s: float
    value: float = 0.0

    KINDS = ("pose_drop", "kill", "bad_plan")

    @classmethod
    def parse(cls, text: str) -> Fault:
        """``pose_drop@T:SECONDS``, ``kill@T:NODE``, ``bad_plan@T``."""
        try:
            kind, rest = text.split("@", 1)
            at, _, value = rest.partition(":")
            f = cls(kind.strip(), float(at), float(value) if value else 0.0)
        except ValueError:
            f = None
        if f is None or f.kind not in cls.KINDS or f.at_s < 0:
            raise ValueError(f"fault {text!r}: expected pose_drop@T:SECONDS, kill@T:NODE or "
                             "bad_plan@T (T in simulated seconds)")
        return f


#: the simulated body's step rate of a scenario: 50 Hz (20 ms) is the resolution the maps
#: were swept at (200 steps a cycle: 25 ms Turn-in-Place, 20 ms Rectilinear) and saves a
#: third of a lockstep cycle's work; the drives still run every control cycle
BODY_RATE_HZ = 50.0


def body_every(rate_hz: float, body_rate_hz: float = BODY_RATE_HZ) -> int:
    """Control cycles per body step (:attr:`sim.assembly.SimRobotConfig.body_every`) for a
    body stepped at ``body_rate_hz`` by a loop at ``rate_hz``.

    Raises:
        ValueError: the body's rate does not divide the control rate.
    """
    n = rate_hz / body_rate_hz if body_rate_hz > 0 else math.nan
    if not (math.isfinite(n) and n >= 1.0 and abs(n - round(n)) < 1e-9):
        raise ValueError(f"body_rate_hz = {body_rate_hz!r}: must divide the control rate "
                         f"rate_hz = {rate_hz!r} (e.g. {rate_hz / 2:g} or {rate_hz:g})")
    return round(n)


def scenario_rig() -> RigSettings:
    """The rig of a scenario unless told: the rig's defaults (100 Hz, the rigid-body world)
    with the body stepped at :data:`BODY_RATE_HZ`."""
    rig = RigSettings()
    every = body_every(rig.daemon.rate_hz or 100.0)
    return replace(rig, robot=replace(rig.robot, body_every=every))


@dataclass(frozen=True)
class RunSettings:
    """Settings of a scenario run: when it ends, what it samples, the faults injected, and
    the rig it runs on (``rig``: the simulated robot and the daemon; the body starts at the
    plan's first waypoint whatever ``rig.robot.start`` says)."""

    time_limit_s: float
    goal_tolerance_mm: float = 150.0
    sample_hz: float = 4.0  # trajectory samples (the JSON); ≥ 2 Hz
    series_hz: float = 10.0  # samples for the pictures
    faults: tuple[Fault, ...] = ()
    rig: RigSettings = field(default_factory=scenario_rig)


def gait_switches(records: Sequence[tuple[str | None, str]]) -> int:
    """Changes of the running gait while a plan runs (blends and holds do not count)."""
    n, last = 0, None
    for gait, mode in records:
        if mode != CycleMode.PLAN or gait is None:
            continue
        if last is not None and gait != last:
            n += 1
        last = gait
    return n


def run_lockstep(robot: Robot, grid: OccupancyGrid, plan: Plan, plan_payload: bytes,
                 goal: tuple[float, float], tables: Mapping[Gait, JointTable], maps: GaitMaps,
                 eds: str | os.PathLike[str], settings: RunSettings,
                 progress: Callable[[float, float, float], None] | None = None,
                 on_live: Callable[[str], None] | None = None) -> ScenarioResult:
    """Run a plan on the whole simulated robot in lockstep (see the module doc), on the rig
    of ``settings.rig`` with the body at the plan's first waypoint.

    ``progress(sim_time_s, time_limit_s, distance_to_goal_mm)`` is called every 10 s of
    simulated time, for a long run's progress line; ``on_live(url)`` once the live view
    (``settings.rig.foxglove_port``) serves.

    Raises:
        LockstepError: frames or poses did not arrive (a stack problem, not the robot's).
        ZenohError: Zenoh could not open on loopback.
    """
    wall0 = time.perf_counter()
    s = settings
    w0 = plan.waypoints[0]
    rig_settings = replace(s.rig, robot=replace(s.rig.robot,
                                                start=(w0.x_mm, w0.y_mm, w0.theta_deg)))
    with LockstepRig(robot, tables, maps, eds, rig_settings) as rig:
        if rig.live is not None and on_live is not None:
            on_live(rig.live.url)
        for f in s.faults:
            if f.kind == "pose_drop":
                rig.sim.poses.drop(f.at_s, f.value)
        rig.publish_first_pose()
        upload = rig.call(rig.keys.plan, plan_payload)
        rig.await_request(upload)
        rig.cycle()  # stores the plan
        reply = upload.result(m.PlanReply)
        if not reply.accepted:
            raise LockstepError(f"the daemon rejected the plan: {reply.reasons}")
        start = rig.call(rig.keys.cmd, m.encode(m.Command(cmd="start")))
        rig.await_request(start)
        result = _run(rig, grid, goal, plan, s, wall0, progress)
        ok = start.result(m.CommandReply)
        if not ok.ok:
            raise LockstepError(f"the daemon refused start: {ok.error}")
        return result


def _run(rig: LockstepRig, grid: OccupancyGrid, goal: tuple[float, float], plan: Plan,
         s: RunSettings, wall0: float,
         progress: Callable[[float, float, float], None] | None = None) -> ScenarioResult:
    """Cycle until the plan is done, the time limit or a second after a fault; the
    trajectory, the clearance and the fault reports on the way."""
    sim, loop, controller = rig.sim, rig.loop, rig.controller
    clear = Clearance(grid.blocked, grid.resolution_mm, grid.origin_mm,
                      0.5 * controller.robot.body_width_mm)
    track = Track(clear)
    gaits: list[tuple[str | None, CycleMode]] = []
    modes: list[tuple[float, CycleMode, State]] = []
    pending = sorted(s.faults, key=lambda f: f.at_s)
    injected: list[tuple[dict[str, Any], Call | None]] = []
    end = "time_limit"
    fault_at: float | None = None
    next_progress = 10.0
    est_max, est_err = 0.0, None
    while loop.t_s < s.time_limit_s - 1e-9:
        t = loop.t_s
        while pending and pending[0].at_s <= t + 1e-9:
            injected.append(_inject(pending.pop(0), t, rig))
        rec = rig.cycle()
        est_err = _estimate_error(controller, sim)
        if est_err is not None:
            est_max = max(est_max, est_err)
        gaits.append((rec.gait, rec.mode))
        modes.append((rec.t_s, rec.mode, rec.state))
        t_new = loop.t_s
        track.sample(t_new, sim, rec, s)
        if progress is not None and t_new >= next_progress - 1e-9:
            next_progress += 10.0
            px, py, _ = sim.physics.pose_mm_deg
            progress(t_new, s.time_limit_s, math.hypot(px - goal[0], py - goal[1]))
        if rec.mode is CycleMode.DONE:
            end = "goal"
            break
        if rec.state is State.FAULT and fault_at is None:
            fault_at = t_new
        if fault_at is not None and t_new - fault_at >= 1.0:
            end = "fault"
            break
    track.last(loop.t_s, sim)
    x, y, _ = sim.physics.pose_mm_deg
    err = math.hypot(x - goal[0], y - goal[1])
    reports = [_finish(rep, call) for rep, call in injected]
    _report_faults(reports, modes, controller)
    return ScenarioResult(
        reached=err <= s.goal_tolerance_mm, final_error_mm=err, collisions=track.collisions,
        min_clearance_mm=track.min_clear, sim_time_s=loop.t_s,
        wall_time_s=time.perf_counter() - wall0, gait_switches=gait_switches(gaits),
        trajectory=track.samples, series=track.series, faults=reports if s.faults else None,
        end=end, end_detail="; ".join(controller.fault_history) if end == "fault" else "",
        plan_duration_s=plan.duration_s, fixes=sim.poses.counts(),
        estimate_error_mm=(None if est_err is None else {"max": est_max, "final": est_err}),
        paused_uncertain_s=controller.uncertain_s,
        estimate_fixes={"accepted": controller.estimate.fixes_accepted,
                        "refused": controller.estimate.refusal_counts,
                        "restarts": controller.estimate.restarts})


def _estimate_error(controller: Controller, sim: SimRobot) -> float | None:
    """How far the daemon's estimate is from the simulated truth now (mm; None: none yet)."""
    est = controller.estimate.pose_mm_deg()
    if est is None:
        return None
    x, y, _ = sim.physics.pose_mm_deg
    return math.hypot(est[0] - x, est[1] - y)


class Track:
    """The trajectory samples (JSON), the series (pictures) and the clearance."""

    def __init__(self, clear: Clearance) -> None:
        self.clear = clear
        self.samples: list[Sample] = []
        self.series: list[SeriesPoint] = []
        self.min_clear = math.inf
        self.collisions = 0
        self._next_sample = 0.0
        self._next_series = 0.0

    def _chain(self, t: float, sim: SimRobot) -> None:
        pts = sim.physics.links_xy_mm()
        c = self.clear.of_chain(pts)
        self.min_clear = min(self.min_clear, c)
        self.collisions += int(c < 0.0)
        self.samples.append(Sample(t, sim.physics.pose_mm_deg, pts))

    def sample(self, t: float, sim: SimRobot, rec: CycleRecord, s: RunSettings) -> None:
        if t >= self._next_sample - 1e-9:
            self._next_sample += 1.0 / s.sample_hz
            self._chain(t, sim)
        if t >= self._next_series - 1e-9:
            self._next_series += 1.0 / s.series_hz
            self.series.append(SeriesPoint(t, sim.physics.pose_mm_deg[2],
                                           math.degrees(float(sim.physics.xi[2])), rec.gait,
                                           rec.param, rec.mode.value))

    def last(self, t: float, sim: SimRobot) -> None:
        if not self.samples or self.samples[-1].t_s < t - 1e-9:
            self._chain(t, sim)


def _inject(f: Fault, t: float, rig: LockstepRig) -> tuple[dict[str, Any], Call | None]:
    rep: dict[str, Any] = {"kind": f.kind, "at_s": round(t, 3)}
    call = None
    if f.kind == "pose_drop":
        rep["duration_s"] = f.value  # the stream drops it (set up before the run)
    elif f.kind == "kill":
        rig.sim.drives.kill(int(f.value))
        rep["node"] = int(f.value)
    elif f.kind == "bad_plan":  # refused by the plan checks: no cycle is involved
        call = rig.call(rig.keys.plan, MALFORMED_PLAN)
    return rep, call


def _finish(rep: dict[str, Any], call: Call | None) -> dict[str, Any]:
    if call is not None:
        reply = call.result(m.PlanReply)
        rep["accepted"] = reply.accepted
        rep["reasons"] = [{"field": p.field, "value": p.value, "problem": p.problem}
                          for p in reply.reasons]
    return rep


def _report_faults(reports: list[dict[str, Any]],
                   modes: list[tuple[float, CycleMode, State]], controller: Controller) -> None:
    """What the daemon did after each fault, read from its cycle records."""
    for rep in reports:
        t0 = rep["at_s"]
        after = [(t, mode, state) for t, mode, state in modes if t >= t0]
        if rep["kind"] == "pose_drop":
            held = [t for t, mode, _ in after
                    if mode in (CycleMode.NO_POSE, CycleMode.UNCERTAIN)]
            rep["held_from_s"] = round(held[0], 3) if held else None
            rep["held_until_s"] = round(held[-1], 3) if held else None
            resumed = [t for t, mode, _ in after
                       if held and t > held[-1] and mode is CycleMode.PLAN]
            rep["resumed_at_s"] = round(resumed[0], 3) if resumed else None
            rep["outcome"] = ("held, then resumed" if held and resumed else
                              "held, not resumed" if held else "not held: went on on the estimate")
        elif rep["kind"] == "kill":
            faulted = [t for t, _, state in after if state is State.FAULT]
            rep["fault_at_s"] = round(faulted[0], 3) if faulted else None
            rep["faults"] = list(controller.fault_history)
            named = any(f"node {rep['node']}" in x for x in controller.fault_history)
            rep["outcome"] = ("fault reported, naming the node" if faulted and named else
                              "fault reported" if faulted else "no fault")
        elif rep["kind"] == "bad_plan":
            window = [mode for t, mode, _ in after if t <= t0 + 1.0]
            rep["motion_continued"] = bool(window) and all(mode is CycleMode.PLAN
                                                           for mode in window)
            rep["outcome"] = ("rejected, motion continued" if not rep["accepted"]
                              and rep["motion_continued"] else "not as specified")
