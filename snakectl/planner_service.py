"""The planning service on the bus: plan for any robot that is up, check, upload, report.

:class:`PlannerService` is handed an open zenoh session and the occupancy maps it plans on
(by name). It declares:

- ``snake/planner/request`` (queryable): a :class:`~drivers.fleet_messages.PlanRequest`,
  answered with a :class:`~drivers.fleet_messages.PlanAnswer` when the request is done
  (``options.wait`` false: at once, ``queued``);
- ``snake/planner/cancel`` (queryable): a :class:`~drivers.fleet_messages.CancelRequest`,
  answered with a :class:`~drivers.fleet_messages.CancelReply`;
- ``snake/planner/progress/<request_id>`` (published): a
  :class:`~drivers.fleet_messages.PlanProgress` at each step — ``queued``, ``planning``,
  ``checking``, ``uploading``, then ``done``, ``failed`` or ``cancelled``;
- a liveliness subscriber on ``snake/*/alive``: the robots that are up.

A request's steps: decode it (strictly, size first, as the daemon reads what it is sent);
the robot must be up (its ``alive`` token); its description and maps are asked of its
daemon (``snake/<robot>/description``) and checked; its pose is its daemon's estimate (the
``estimate`` of its ``status``: the pose it tracks plans on); the goal must lie in the map;
then the plan is made in a worker process (:func:`snakectl.planner_jobs.plan_job`: the
pipeline of ``snakectl plan``), checked in a worker as the daemon's intake will check it
(:func:`snakectl.planner_jobs.check_job`), and uploaded to the daemon as ``snakectl
upload`` sends a file. Every refusal is a reason naming the field and the value.

Threads: the zenoh callbacks do nothing of size — the request queryable checks the size
and the number of requests in hand and passes the payload to a runner thread; the cancel
queryable flips a flag and answers. Each request has a runner thread (at most
``max_active``, more are answered "busy"), which mostly waits: on the bus, and on the
process pool (``workers`` spawned processes), where all planning and checking runs. A
cancelled request is final at once (its answer and its progress say ``cancelled``); a
worker already planning it is not interrupted (a process pool cannot stop one task), its
result is discarded and nothing is uploaded; a request not yet started never runs.
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import math
import multiprocessing
import os
import threading
import time
import uuid
from collections import OrderedDict
from collections.abc import Callable, Mapping
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

import numpy as np
import zenoh

from drivers import fleet_messages as fm
from drivers import messages as m
from drivers.zenoh_bus import (
    PendingQuery,
    Service,
    is_alive,
    publish,
    request,
    serve,
    serve_deferred,
    subscribe,
)
from drivers.zenoh_config import ZenohError, keys
from gaits.errors import ConfigError
from gaits.errors import Problem as Reason
from gaits.maps import GaitMaps
from gaits.robot import robot_from_mapping
from planner.errors import PlanningError
from planner.plan import decode_plan, encode_plan
from planner.schedule import FleetSchedule, ScheduleConflict
from planner.world import OccupancyGrid
from snakectl.planner_jobs import JobResult, PlanJob, check_job, plan_job

log = logging.getLogger(__name__)

FINAL = ("done", "failed", "cancelled")


@dataclass(frozen=True)
class ServiceSettings:
    """The service's bounds.

    - ``workers`` 2: planning processes (a request plans on one core; more workers than
      cores only share them).
    - ``max_active`` 16: requests in hand (queued or running); one more is answered "busy"
      at once, so a flood costs a reply each, not a thread or a process each.
    - ``pose_timeout_s`` 2 s: how long to wait for the robot's status (published at 10 Hz).
    - ``bus_timeout_s`` 3 s: how long its daemon may take to give its description.
    - ``upload_timeout_s`` 10 s: how long its daemon may take to answer the upload.
    - ``plan_timeout_s`` 120 s: how long planning (or checking) may take once a worker has
      it — the wait for a free worker does not count; the rooms map plans in about 5 s. A
      request past it fails; its worker finishes and is free again.
    - ``queue_timeout_s`` 900 s: how long a request may wait for a free worker (ten rooms
      requests on two workers wait up to about 25 s each at a load of 12); past it the
      request fails, saying so.
    - ``watch_period_s`` 1 s: how often the robots with a plan in the fleet's schedule are
      compared with where it has them (their status comes at 10 Hz).
    - ``takeover_s`` 5 s: how soon a plan sent to hold a robot has taken over (the daemon
      takes a new plan at the end of the running gait cycle, 5 s at most).
    - ``finished_kept`` 256: final outcomes remembered, for a late cancel's answer and so
      that a request id is not used twice.
    """

    workers: int = 2
    max_active: int = 16
    pose_timeout_s: float = 2.0
    bus_timeout_s: float = 3.0
    upload_timeout_s: float = 10.0
    plan_timeout_s: float = 120.0
    queue_timeout_s: float = 900.0
    watch_period_s: float = 1.0
    takeover_s: float = 5.0
    max_request_bytes: int = fm.MAX_REQUEST_BYTES
    finished_kept: int = 256

    def __post_init__(self) -> None:
        for name, lo, hi in (("workers", 1, 64), ("max_active", 1, 1024),
                             ("finished_kept", 1, 100_000)):
            v = getattr(self, name)
            if not isinstance(v, int) or not lo <= v <= hi:
                raise ConfigError(name, v, f"must be an integer in [{lo}, {hi}]")
        for name in ("pose_timeout_s", "bus_timeout_s", "upload_timeout_s", "plan_timeout_s",
                     "queue_timeout_s", "watch_period_s", "takeover_s"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and 0 < v <= 3600):
                raise ConfigError(name, v, "must be in (0, 3600] s")


class _Request:
    """One request in hand: its id, robot, state, the query to answer (None once answered
    or when answered at once), the worker's future, and whether it was cancelled."""

    def __init__(self, message: fm.PlanRequest, request_id: str,
                 query: PendingQuery | None) -> None:
        self.message = message
        self.id = request_id
        self.robot = message.robot
        self.state: fm.RequestState = "queued"
        self.query = query
        self.future: cf.Future[Any] | None = None
        self.cancelled = False
        self.wake = threading.Event()  # the worker finished, or the request was cancelled
        self.answer: fm.PlanAnswer | None = None


class RequestRefused(Exception):
    """A step of a request found a reason to stop (carried as wire problems)."""

    def __init__(self, *reasons: m.Problem) -> None:
        self.reasons = reasons
        super().__init__("; ".join(str(r) for r in reasons))


def _reason(field: str, value: Any, problem: str) -> m.Problem:
    return m.problems_of([Reason(field, value, problem)])[0]


def grid_from_document(doc: fm.MapDocument) -> OccupancyGrid:
    """The occupancy grid of an inline map (rows from the south edge, ``#`` blocked)."""
    blocked = np.array([[c == "#" for c in row] for row in doc.rows], dtype=bool)
    return OccupancyGrid(blocked, doc.resolution_mm, (doc.origin_mm[0], doc.origin_mm[1]),
                         doc.name)


def _warm() -> int:
    """Run once in each worker when the service opens: the imports are paid then."""
    time.sleep(0.2)  # long enough that every worker of the pool is started for one
    return os.getpid()


def _worker_init() -> None:
    try:
        os.nice(5)  # a daemon on the same machine keeps its loop first
    except OSError:
        pass


class PlannerService:
    """The planning service (see the module doc); :meth:`open`, then :meth:`close`.

    ``maps``: the occupancy grids it plans on, by name; ``default_map`` the one used when a
    request names none (default: the first). ``plan_fn`` and ``check_fn`` run in the
    workers (picklable, module-level functions); ``clock`` stamps the progress (Unix s);
    ``on_final(answer)`` is told each request's final answer (on the thread that made it
    final: keep it short).
    """

    def __init__(self, session: zenoh.Session, maps: Mapping[str, OccupancyGrid],
                 default_map: str | None = None, settings: ServiceSettings | None = None, *,
                 plan_fn: Callable[[PlanJob], JobResult] = plan_job,
                 check_fn: Callable[..., list[Any]] = check_job,
                 clock: Callable[[], float] = time.time,
                 on_final: Callable[[fm.PlanAnswer], object] | None = None,
                 schedule: FleetSchedule | None = None) -> None:
        self.session = session
        self.maps = dict(maps)
        if default_map is not None and default_map not in self.maps:
            raise ConfigError("default map", default_map, "is not one of the maps given ("
                              + (", ".join(self.maps) or "none") + ")")
        self.default_map = default_map or next(iter(self.maps), None)
        self.settings = settings or ServiceSettings()
        self.plan_fn, self.check_fn, self.clock = plan_fn, check_fn, clock
        self.on_final = on_final
        #: the fleet's schedule (None: plans are not checked against each other)
        self.schedule = schedule
        self._schedule_lock = threading.Lock()
        self._plan_request: dict[str, str] = {}  # robot → the request its plan came from
        self.reports: list[fm.BehindReport] = []  # the last 256 published
        self._stop = threading.Event()
        self._watcher: threading.Thread | None = None
        self._lock = threading.Lock()
        self._active: dict[str, _Request] = {}
        self._runners = 0
        self._finished: OrderedDict[str, fm.PlanAnswer] = OrderedDict()
        self._alive: set[str] = set()
        self._seen: set[str] = set()
        self._status: dict[str, tuple[m.Status, float]] = {}
        self._status_subs: dict[str, Any] = {}
        self._declared: list[Any] = []
        self._pool: cf.ProcessPoolExecutor | None = None
        #: one per worker: a job is handed to the pool only when a worker is free, so that
        #: plan_timeout_s counts the planning, not the wait (queue_timeout_s bounds that)
        self._slots = threading.BoundedSemaphore(self.settings.workers)
        self._threads: cf.ThreadPoolExecutor | None = None
        self.counts = {"received": 0, "busy": 0, "done": 0, "failed": 0, "cancelled": 0}

    # ------------------------------------------------------------------ set-up
    def open(self, warm_timeout_s: float = 120.0) -> PlannerService:
        """Start the workers (each imports the planner before this returns) and declare the
        service on the bus."""
        s = self.settings
        self._pool = self._new_pool()
        warm = [self._pool.submit(_warm) for _ in range(s.workers)]
        cf.wait(warm, warm_timeout_s)
        self._threads = cf.ThreadPoolExecutor(s.max_active, thread_name_prefix="plan-request")
        self._liveliness = self.session.liveliness().declare_subscriber(
            "snake/*/alive", self._on_alive, history=True)
        self._request_srv = serve_deferred(self.session, fm.PLANNER_REQUEST, self._on_request)
        self._cancel_srv: Service = serve(self.session, fm.PLANNER_CANCEL, self._on_cancel)
        self._declared = [self._request_srv, self._cancel_srv]
        if self.schedule is not None:
            self._watcher = threading.Thread(target=self._watch, name="plan-schedule-watch",
                                             daemon=True)
            self._watcher.start()
        return self

    def close(self) -> None:
        """Undeclare, cancel what is in hand (each answered ``cancelled``), stop the runner
        threads and the workers (waiting for a plan a worker is making: a process pool
        cannot stop one task). Every step runs even if one before it fails."""
        steps: list[Callable[[], object]] = [d.close for d in self._declared]
        steps.append(self._stop.set)
        if self._watcher is not None:
            steps.append(lambda: self._watcher.join(30.0) if self._watcher else None)
        steps.append(lambda: self._liveliness.undeclare())
        steps.append(self._cancel_all)
        steps += [sub.close for sub in list(self._status_subs.values()) if sub is not None]
        if self._threads is not None:
            steps.append(lambda: self._threads.shutdown(wait=True, cancel_futures=True)
                         if self._threads else None)
        if self._pool is not None:
            steps.append(lambda: self._pool.shutdown(wait=True, cancel_futures=True)
                         if self._pool else None)
        for step in steps:
            try:
                step()
            except Exception:
                log.exception("planner service teardown step failed")
        self._declared = []

    def __enter__(self) -> PlannerService:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def alive_robots(self) -> tuple[str, ...]:
        with self._lock:
            return tuple(sorted(self._alive))

    @property
    def active(self) -> int:
        """Requests in hand (runner threads busy)."""
        with self._lock:
            return self._runners

    # ------------------------------------------------------------------ callbacks
    def _on_alive(self, sample: zenoh.Sample) -> None:
        parts = str(sample.key_expr).split("/")
        if len(parts) != 3:
            return
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(parts[1])
                self._seen.add(parts[1])
            else:
                self._alive.discard(parts[1])

    def _count(self, what: str) -> None:
        with self._lock:
            self.counts[what] = self.counts.get(what, 0) + 1

    def _on_request(self, q: PendingQuery) -> None:
        """The queryable's callback: the size, the room, then the runner's thread."""
        self._count("received")
        limit = self.settings.max_request_bytes
        if q.size_bytes > limit:  # refused unread
            q.reply(m.encode(fm.PlanAnswer(state="failed", accepted=False, reasons=(
                _reason("$", f"{q.size_bytes} bytes", f"must be at most {limit} bytes"),))))
            return
        with self._lock:
            room = self._runners < self.settings.max_active and self._threads is not None
            if room:
                self._runners += 1
        if not room:
            self._count("busy")
            q.reply(m.encode(fm.PlanAnswer(state="failed", accepted=False, reasons=(
                _reason("$", None, f"busy: {self.settings.max_active} requests are in hand; "
                        "send it again later"),))))
            return
        assert self._threads is not None
        try:
            self._threads.submit(self._run, q)
        except RuntimeError:  # shut down meanwhile
            with self._lock:
                self._runners -= 1
            q.reply(m.encode(fm.PlanAnswer(state="failed", accepted=False, reasons=(
                _reason("$", None, "the planner service is stopping"),))))

    def _on_cancel(self, payload: bytes) -> bytes:
        try:
            req = m.decode_untrusted(payload, fm.CancelRequest)
        except m.MessageError as exc:
            return m.encode(fm.CancelReply(request_id="-", cancelled=False,
                                           reasons=exc.problems[:1000]))
        return m.encode(self.cancel(req.request_id))

    def cancel(self, request_id: str) -> fm.CancelReply:
        """Cancel a request in hand: final at once (answered and published
        ``cancelled``); its worker's result, if one is running, is discarded."""
        with self._lock:
            r = self._active.get(request_id)
            done = self._finished.get(request_id)
            if r is not None and r.state == "uploading":
                return fm.CancelReply(request_id=request_id, cancelled=False, state="uploading",
                                      reasons=(_reason("request_id", request_id,
                                               "too late: the plan is being uploaded (stop "
                                               "the robot with snakectl cmd stop)"),))
            if r is not None:
                r.cancelled = True
                r.wake.set()  # its runner stops waiting for the worker
                if r.future is not None:
                    r.future.cancel()  # never runs if not started
        if r is None:
            if done is not None:
                return fm.CancelReply(request_id=request_id, cancelled=False, state=done.state,
                                      reasons=(_reason("request_id", request_id,
                                                       f"already {done.state}"),))
            return fm.CancelReply(request_id=request_id, cancelled=False, reasons=(
                _reason("request_id", request_id, "no such request in hand"),))
        self._finish(r, "cancelled", (_reason("request_id", request_id, "cancelled"),))
        return fm.CancelReply(request_id=request_id, cancelled=True, state="cancelled")

    def _cancel_all(self) -> None:
        with self._lock:
            ids = list(self._active)
        for rid in ids:
            self.cancel(rid)

    # ------------------------------------------------------------------ a request
    def _run(self, q: PendingQuery) -> None:
        """One request on its runner thread (module doc)."""
        r: _Request | None = None
        try:
            r = self._admit(q)
            if r is not None:
                self._serve(r)
        except RequestRefused as exc:
            if r is not None:
                self._finish(r, "failed", exc.reasons)
        except Exception as exc:  # a bug must cost one request, not the service
            log.exception("a plan request failed")
            if r is not None:
                self._finish(r, "failed", (_reason("$", None, f"the planner service failed: "
                                                   f"{type(exc).__name__}: {exc}"),))
            else:
                q.reply(m.encode(fm.PlanAnswer(state="failed", accepted=False, reasons=(
                    _reason("$", None, f"{type(exc).__name__}: {exc}"),))))
        finally:
            with self._lock:
                self._runners -= 1

    def _admit(self, q: PendingQuery) -> _Request | None:
        """Decode the request and take it in hand (None: refused and answered here)."""
        try:
            req = m.decode_untrusted(q.payload(), fm.PlanRequest,
                                     max_bytes=self.settings.max_request_bytes, max_depth=8)
        except m.MessageError as exc:
            self._count("failed")
            q.reply(m.encode(fm.PlanAnswer(state="failed", accepted=False,
                                           reasons=exc.problems[:1000])))
            return None
        rid = req.request_id or uuid.uuid4().hex[:16]
        with self._lock:
            taken = rid in self._active or rid in self._finished
            if not taken:
                r = _Request(req, rid, q if req.options.wait else None)
                self._active[rid] = r
        if taken:
            self._count("failed")
            q.reply(m.encode(fm.PlanAnswer(request_id=rid, robot=req.robot, state="failed",
                                           accepted=False, reasons=(_reason(
                                               "request_id", rid, "already used by another "
                                               "request of this service"),))))
            return None
        self._progress(r)
        if not req.options.wait:
            q.reply(m.encode(fm.PlanAnswer(request_id=rid, robot=req.robot, state="queued",
                                           accepted=True)))
        return r

    def _serve(self, r: _Request) -> None:
        req = r.message
        self._check_alive(req.robot)
        desc = self._description(req.robot)
        grid = self._grid(req.map)
        pose = self._pose(req.robot)
        self._check_in_map(grid, req.goal, pose)
        job = PlanJob(request_id=r.id, robot=desc.description, maps=desc.maps, grid=grid,
                      start=pose, goal=(req.goal.x_mm, req.goal.y_mm),
                      heading_deg=req.goal.theta_deg,
                      created=datetime.now(UTC).isoformat(timespec="seconds"),
                      tracking_margin_mm=req.options.tracking_margin_mm,
                      goal_tolerance_mm=req.options.goal_tolerance_mm)
        result: JobResult = self._in_worker(r, "planning", self.plan_fn, job)
        if result.plan is None:
            raise RequestRefused(*m.problems_of(result.problems))
        problems = self._in_worker(r, "checking", self.check_fn, result.plan, req.robot,
                                   desc.maps, desc.plan_max_bytes, desc.plan_max_waypoints)
        if problems:
            raise RequestRefused(*m.problems_of(problems))
        if not req.options.upload:
            self._finish(r, "done", (), duration_s=result.duration_s,
                         waypoints=result.waypoints, planning_s=result.planning_s)
            return
        if not self._step(r, "uploading"):
            return
        self._check_alive(req.robot, when=" while its plan was made; nothing was uploaded")
        payload, duration_s, wait_s = result.plan, result.duration_s, None
        if self.schedule is not None:
            payload, duration_s, wait_s = self._schedule_plan(r, desc, result.plan, pose)
        try:
            data = request(self.session, keys(req.robot).plan, payload,
                           self.settings.upload_timeout_s)
            reply = m.decode(data, m.PlanReply)
        except (ZenohError, m.MessageError) as exc:
            self._unschedule(req.robot, pose, desc)
            raise RequestRefused(_reason("robot", req.robot, f"the upload failed: {exc}")
                                 ) from None
        if not reply.accepted:
            self._unschedule(req.robot, pose, desc)
            raise RequestRefused(*reply.reasons[:1000])
        self._finish(r, "done", (), plan_id=reply.plan_id, duration_s=duration_s,
                     waypoints=reply.waypoints, planning_s=result.planning_s, wait_s=wait_s)

    def _in_worker(self, r: _Request, state: fm.RequestState, fn: Callable[..., Any],
                   *args: Any) -> Any:
        """``fn(*args)`` in a worker process, as step ``state`` of ``r``: first a free
        worker (at most ``queue_timeout_s``), then the work (at most ``plan_timeout_s``)."""
        self._take_slot(r, state)
        with self._lock:
            if r.cancelled:
                self._slots.release()
                raise _Cancelled
            pool = self._pool
            assert pool is not None
            fut: cf.Future[Any] | None = None
            try:
                fut = pool.submit(fn, *args)
            except BrokenProcessPool:
                self._slots.release()
            if fut is not None:
                r.future = fut
                r.wake.clear()
                fut.add_done_callback(lambda _f: r.wake.set())
                fut.add_done_callback(lambda _f: self._slots.release())  # the worker is free
        if fut is None:
            self._renew(pool)
            raise RequestRefused(_reason("plan", None, "the planning workers had died; new "
                                         "ones are started: send the request again"))
        if not self._step(r, state):
            raise _Cancelled
        limit = self.settings.plan_timeout_s
        r.wake.wait(limit)  # the worker's result, or a cancel: nobody waits for a cancelled one
        if r.cancelled:
            raise _Cancelled
        try:
            out = fut.result(timeout=0)
        except cf.CancelledError:
            raise _Cancelled from None
        except cf.TimeoutError:
            raise RequestRefused(_reason(
                "plan", None, f"{state} took longer than {limit:g} s (plan_timeout_s); the "
                "worker finishes it and its result is discarded")) from None
        except BrokenProcessPool as exc:  # a worker was killed (out of memory, a signal)
            self._renew(pool)
            raise RequestRefused(_reason("plan", None, f"the worker process died while "
                                         f"{state} ({exc}); new workers are started: send "
                                         "the request again")) from None
        if r.cancelled:  # finished meanwhile: discarded
            raise _Cancelled
        return out

    def _take_slot(self, r: _Request, state: fm.RequestState) -> None:
        """Wait for a free worker (the request stays ``queued`` meanwhile)."""
        limit = self.settings.queue_timeout_s
        deadline = time.monotonic() + limit
        while not self._slots.acquire(timeout=0.05):
            if r.cancelled:
                raise _Cancelled
            if time.monotonic() >= deadline:
                raise RequestRefused(_reason(
                    "plan", None, f"no worker was free for {limit:g} s (queue_timeout_s) "
                    f"before {state}: {self.settings.workers} workers, "
                    f"{self.active} requests in hand; send it again later"))

    def _renew(self, broken: cf.ProcessPoolExecutor) -> None:
        """Replace a pool one of whose processes died (every request on it has failed)."""
        with self._lock:
            if self._pool is not broken:
                return  # renewed already
            self._pool = self._new_pool()
            self.counts["pool_restarts"] = self.counts.get("pool_restarts", 0) + 1  # locked
        broken.shutdown(wait=False, cancel_futures=True)

    def _new_pool(self) -> cf.ProcessPoolExecutor:
        return cf.ProcessPoolExecutor(self.settings.workers,
                                      multiprocessing.get_context("spawn"),
                                      initializer=_worker_init)

    # ------------------------------------------------------------------ the schedule
    def _schedule_plan(self, r: _Request, desc: fm.RobotDescription, payload: bytes,
                       pose: tuple[float, float, float]) -> tuple[bytes, float, float]:
        """The plan put in the fleet's schedule from now: (its JSON as issued, with a wait at
        its start where another robot's body is in the way; its duration; the wait)."""
        assert self.schedule is not None
        plan = decode_plan(payload)
        body = robot_from_mapping(desc.description, source="the robot's description")
        self._place_idle(r.robot)
        with self._schedule_lock:
            try:
                issued = self.schedule.issue(r.robot, plan, self.clock(), body)
            except ScheduleConflict as exc:
                raise RequestRefused(_reason("plan", exc.other, str(exc))) from None
            except PlanningError as exc:
                raise RequestRefused(_reason("plan", None, str(exc))) from None
            self._plan_request[r.robot] = r.id
        wait = issued.waypoints[1].t_s - issued.waypoints[0].t_s if issued is not plan else 0.0
        return encode_plan(issued).encode(), issued.duration_s, wait

    def _unschedule(self, robot: str, pose: tuple[float, float, float],
                    desc: fm.RobotDescription) -> None:
        """Its plan was not stored: the robot stays where it is in the schedule."""
        if self.schedule is not None:
            with self._schedule_lock:
                self.schedule.place(robot, pose, robot_from_mapping(desc.description))
                self._plan_request.pop(robot, None)

    def _place_idle(self, robot: str) -> None:
        """Every other robot that is up and has no plan in the schedule occupies its pose
        (its status' estimate; a robot whose status has not come yet is asked for it here,
        at most ``pose_timeout_s``)."""
        assert self.schedule is not None
        for other in self.alive_robots:
            if other == robot or self.schedule.plan_of(other) is not None:
                continue
            try:
                pose = self._pose(other)
            except RequestRefused as exc:  # no pose: nothing to place
                log.warning("robot %s not placed in the schedule: %s", other, exc)
                continue
            with self._schedule_lock:
                if self.schedule.plan_of(other) is None:
                    self.schedule.place(other, pose)

    def _watch(self) -> None:
        """Every ``watch_period_s``: each robot with a plan in the schedule against where the
        schedule has it (:meth:`check_progress`)."""
        while not self._stop.wait(self.settings.watch_period_s):
            try:
                self.check_progress()
            except Exception:
                log.exception("the schedule's watch failed")

    def check_progress(self) -> list[fm.BehindReport]:
        """Compare every robot with a plan in the schedule with its latest status' estimate;
        a robot behind by more than the allowance is reported (on its request's
        ``progress/<id>/behind``), moved later in the schedule, and the robots issued after
        it that now meet it are held: each is sent the rest of its plan with a wait first."""
        assert self.schedule is not None
        out = []
        now = self.clock()
        for robot, rid in list(self._plan_request.items()):
            got = self._status.get(robot)
            if got is None or got[0].estimate is None or \
                    time.monotonic() - got[1] > self.settings.pose_timeout_s:
                continue
            est = got[0].estimate
            pose = (est.x_mm, est.y_mm, est.theta_deg)
            with self._schedule_lock:
                late = self.schedule.behind(robot, now, pose)
                if late is None or late.lag_s < self.schedule.settings.step_s:
                    continue
                held = self.schedule.hold_behind(robot, now, late.lag_s,
                                                 self.settings.takeover_s)
            sent, refused = [], []
            for h in held:
                if h.plan is None:
                    refused.append(_reason("held", h.robot, h.reason))
                    continue
                try:
                    data = request(self.session, keys(h.robot).plan,
                                   encode_plan(h.plan).encode(), self.settings.upload_timeout_s)
                    reply = m.decode(data, m.PlanReply)
                    if reply.accepted:
                        sent.append(h.robot)
                        continue
                    why = "; ".join(p.problem for p in reply.reasons[:3])
                except (ZenohError, m.MessageError) as exc:
                    why = str(exc)
                refused.append(_reason("held", h.robot, f"its held plan was not stored: {why}"))
            report = fm.BehindReport(
                request_id=rid, robot=robot, t_s=max(now, 0.0), distance_mm=late.distance_mm,
                lag_s=late.lag_s, allowance_mm=self.schedule.settings.allowance_mm,
                expected=late.expected, pose=pose, held=tuple(sent), not_held=tuple(refused))
            try:
                publish(self.session, fm.behind_key(rid), report)
            except ZenohError as exc:
                log.warning("behind report of %s not published: %s", robot, exc)
            self.reports = [*self.reports[-255:], report]
            out.append(report)
        return out

    # ------------------------------------------------------------------ the steps' checks
    def _check_alive(self, robot: str, when: str = "") -> None:
        with self._lock:
            up, seen, others = robot in self._alive, robot in self._seen, sorted(self._alive)
        if up:
            return
        try:  # the liveliness history may not be in yet (a service just opened)
            if not when and is_alive(self.session, robot, 1.0):
                return
        except Exception:
            pass
        if seen:
            raise RequestRefused(_reason("robot", robot, "its daemon is not alive (its token "
                                         f"snake/{robot}/alive went away){when}"))
        raise RequestRefused(_reason("robot", robot, f"no such robot on the bus (no token "
                                     f"snake/{robot}/alive; up: "
                                     + (", ".join(others) or "none") + ")"))

    def _description(self, robot: str) -> fm.RobotDescription:
        key = keys(robot).description
        try:
            data = request(self.session, key, b"", self.settings.bus_timeout_s)
            desc = m.decode_untrusted(data, fm.RobotDescription,
                                      max_bytes=fm.MAX_DESCRIPTION_BYTES, max_depth=16)
        except ZenohError as exc:
            raise RequestRefused(_reason("robot", robot, f"its description could not be had "
                                         f"({exc})")) from None
        except m.MessageError as exc:
            raise RequestRefused(*(_reason(p.field if p.field.startswith("description")
                                           else "description." + p.field, p.value,
                                           f"{p.problem} (in {key})")
                                   for p in exc.problems[:100])) from None
        if desc.robot != robot:
            raise RequestRefused(_reason("description.robot", desc.robot,
                                         f"the daemon on {key} describes another robot"))
        try:  # checked here, so that a bad one is named before a worker is spent on it
            robot_from_mapping(desc.description, source=key)
            GaitMaps.from_mapping(desc.maps, source=key)
        except ConfigError as exc:
            raise RequestRefused(_reason("description", None, str(exc))) from None
        return desc

    def _grid(self, name: str | fm.MapDocument | None) -> OccupancyGrid:
        if isinstance(name, fm.MapDocument):
            return grid_from_document(name)
        if name is None:
            if self.default_map is None:
                raise RequestRefused(_reason("map", None, "this service has no map: give one "
                                             "in the request"))
            return self.maps[self.default_map]
        grid = self.maps.get(name)
        if grid is None:
            raise RequestRefused(_reason("map", name, "not a map of this service (its maps: "
                                         + (", ".join(self.maps) or "none") + ")"))
        return grid

    def _pose(self, robot: str) -> tuple[float, float, float]:
        """The robot's estimate, from a status at most ``pose_timeout_s`` old."""
        with self._lock:
            if robot not in self._status_subs:
                self._status_subs[robot] = None  # declared below, outside the lock
                declare = True
            else:
                declare = False
        if declare:
            def keep(st: m.Status) -> None:  # the subscriber's thread: one dict store
                self._status[robot] = (st, time.monotonic())

            self._status_subs[robot] = subscribe(self.session, keys(robot).status, m.Status,
                                                 keep)
        deadline = time.monotonic() + self.settings.pose_timeout_s
        while True:
            got = self._status.get(robot)
            now = time.monotonic()
            if got is not None and now - got[1] <= self.settings.pose_timeout_s:
                break
            if now >= deadline:
                raise RequestRefused(_reason("robot", robot, "no status from its daemon within "
                                             f"{self.settings.pose_timeout_s:g} s (snake/"
                                             f"{robot}/status): its pose is not known"))
            time.sleep(0.02)
        est = got[0].estimate
        if est is None:
            raise RequestRefused(_reason("pose", None, f"robot {robot!r} has no pose estimate "
                                         "yet (its status carries none: no fix has reached "
                                         "its daemon)"))
        return (est.x_mm, est.y_mm, est.theta_deg)

    @staticmethod
    def _check_in_map(grid: OccupancyGrid, goal: fm.Goal, pose: tuple[float, float, float]
                      ) -> None:
        x0, x1, y0, y1 = grid.extent_mm
        where = (f"the map {grid.name!r} spans x {x0:g}..{x1:g} mm, y {y0:g}..{y1:g} mm")
        out = []
        if not (x0 <= goal.x_mm <= x1 and y0 <= goal.y_mm <= y1):
            out.append(_reason("goal", [goal.x_mm, goal.y_mm], f"outside the map: {where}"))
        if not (x0 <= pose[0] <= x1 and y0 <= pose[1] <= y1):
            out.append(_reason("pose", [round(pose[0], 1), round(pose[1], 1)],
                               f"the robot is outside the map: {where}"))
        if out:
            raise RequestRefused(*out)

    # ------------------------------------------------------------------ state and answers
    def _step(self, r: _Request, state: fm.RequestState) -> bool:
        """Move ``r`` to ``state`` and publish it; False if it is final already."""
        with self._lock:
            if r.state in FINAL or r.cancelled:
                return False
            r.state = state
        self._progress(r)
        return True

    def _finish(self, r: _Request, state: fm.RequestState, reasons: tuple[m.Problem, ...],
                plan_id: str | None = None, duration_s: float | None = None,
                waypoints: int = 0, planning_s: float | None = None,
                wait_s: float | None = None) -> None:
        """Make ``r`` final (once: a later call does nothing), answer and publish it."""
        with self._lock:
            if r.state in FINAL:
                return
            r.state = state
            answer = fm.PlanAnswer(request_id=r.id, robot=r.robot, state=state,
                                   accepted=state == "done", plan_id=plan_id,
                                   duration_s=_time(duration_s), waypoints=waypoints,
                                   planning_s=_time(planning_s), reasons=reasons[:1000],
                                   wait_s=_time(wait_s))
            r.answer = answer
            self._active.pop(r.id, None)
            self._finished[r.id] = answer
            while len(self._finished) > self.settings.finished_kept:
                self._finished.popitem(last=False)
            query, r.query = r.query, None
            self.counts[state] = self.counts.get(state, 0) + 1
        self._progress(r)
        if query is not None:
            query.reply(m.encode(answer))
        if self.on_final is not None:
            try:
                self.on_final(answer)
            except Exception:
                log.exception("on_final failed")

    def _progress(self, r: _Request) -> None:
        a = r.answer
        msg = fm.PlanProgress(request_id=r.id, robot=r.robot, state=r.state,
                              t_s=max(self.clock(), 0.0),
                              plan_id=a.plan_id if a else None,
                              duration_s=a.duration_s if a else None,
                              reasons=a.reasons if a else ())
        try:
            publish(self.session, fm.progress_key(r.id), msg)
        except ZenohError as exc:  # the session closing: the answer still goes
            log.warning("progress of %s not published: %s", r.id, exc)


class _Cancelled(RequestRefused):
    """The request was cancelled meanwhile (already final: nothing more is said)."""


def _time(v: float | None) -> float | None:
    return None if v is None or not math.isfinite(v) else max(float(v), 0.0)
