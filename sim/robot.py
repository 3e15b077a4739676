"""The simulated robot: 12 drives on the CAN bus, the articulated body they move, and a
motion-capture-like pose stream.

:class:`SimRobot` is what stands where the real robot would: the daemon's CAN master talks
to its :class:`~sim.drives.SimDriveSet`, and the body moves by the joint angles those drives
actually reached (:meth:`SimDriveSet.positions_rad`, not the command), through a
:class:`~sim.world.BodyWorld` (the rigid-body world or the shape-centric model). Its pose
goes out through :class:`PoseStream` at a rate, with a latency and Gaussian noise (seeded),
to whatever ``publish`` is given (a Zenoh publisher on ``snake/<robot>/pose``).

Two ways to run it, chosen by the caller, never by the daemon:

- **lockstep** (:meth:`SimRobot.step`): the caller owns a :class:`~drivers.clock.SimClock`
  shared with the master and the drives, and after each control cycle calls ``step(t, dt)``:
  wait until the drives have answered that cycle's SYNC (bounded; :class:`LockstepError`
  names the silent nodes), run the drives' timers at ``t``, move the body one period, publish
  the poses due. Faster than real time, and the same run twice.
- **wall clock** (:meth:`SimRobot.run_wall`): the drives on their own thread, the body
  sampled every period of ``time.monotonic`` (``snakectl sim robot``), moved to the drives'
  demand as they move it over their interpolation period
  (:meth:`~sim.drives.SimDriveSet.interpolated_rad`).

A robot with an IMU (in a world that measures it) has its IMU node on the bus beside the
drives (:class:`~sim.imu_node.SimImuNode`): after each body step it is handed the world's
reading, which it sends at the next SYNC; its heartbeat runs with the drives' timers, and a
lockstep cycle waits for its TPDOs as for theirs.
"""

from __future__ import annotations

import math
import random
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from drivers import messages as m
from gaits.errors import GaitParameterError, check_range
from sim.drives import SimDriveSet
from sim.errors import SimulationError
from sim.imu import ImuSample
from sim.imu_node import SimImuNode
from sim.world import BodyWorld


class LockstepError(SimulationError):
    """The simulated robot could not keep in step with the daemon (frames did not arrive)."""


@dataclass(frozen=True)
class PoseStreamConfig:
    """The simulated absolute-fix source (motion capture, a camera): when it takes a fix,
    how late the fix arrives, its noise, its outages and its outliers.

    - **When:** ``rate_hz`` fixes a second, or, when ``fix_every_s`` is given, one fix every
      ``fix_every_s`` seconds instead (``rate_hz`` is then not used); ``fix_every_s = 0``:
      only the fix at t = 0. The fix at t = 0 is always taken.
    - **Late:** each fix is delivered ``latency_s`` after it was taken (stamped when taken).
    - **Noise:** zero-mean Gaussian, σ ``noise_mm`` in x and y, ``noise_deg`` in θ.
    - **Dropouts** (periods without fixes, as occlusion gives them): outages start at random
      (Poisson) ``dropouts_per_min`` times a minute on average, each lasting an exponentially
      distributed time of mean ``dropout_mean_s``; a fix taken in one is lost. 0: none.
    - **Outliers:** each fix is one with probability ``outlier_probability``: displaced from
      the true pose by a distance uniform in [:data:`OUTLIER_MM`] in a uniformly random
      direction, and in heading by an angle uniform in ±180°, without the Gaussian noise.

    All of it seeded by ``seed`` (noise, dropouts and outliers from separate streams, so one
    setting does not change the others' draws). The fix at t = 0 is never an outlier nor in
    a random dropout: the robot is told where it starts. Defaults: 50 Hz, 10 ms, 1 mm, 0.2°,
    no dropouts, no outliers — a modest motion-capture system.

    Raises:
        GaitParameterError: a value out of its range, naming it (the field, the value, the
            range).
    """

    rate_hz: float = 50.0
    latency_s: float = 0.01
    noise_mm: float = 1.0
    noise_deg: float = 0.2
    seed: int = 0
    fix_every_s: float | None = None
    outlier_probability: float = 0.0
    dropouts_per_min: float = 0.0
    dropout_mean_s: float = 1.0

    def __post_init__(self) -> None:
        check_range("rate_hz", self.rate_hz, 0.1, 1000.0, "Hz")
        check_range("latency_s", self.latency_s, 0.0, 10.0, "s")
        check_range("noise_mm", self.noise_mm, 0.0, 1000.0, "mm")
        check_range("noise_deg", self.noise_deg, 0.0, 180.0, "deg")
        if self.fix_every_s is not None:
            every = check_range("fix_every_s", self.fix_every_s, 0.0, 3600.0, "s")
            if 0.0 < every < 1e-3:
                raise GaitParameterError("fix_every_s", every, rule="must be 0 (the start "
                                         "fix only) or within [0.001, 3600] s")
        check_range("outlier_probability", self.outlier_probability, 0.0, 1.0, "")
        check_range("dropouts_per_min", self.dropouts_per_min, 0.0, 600.0, "/min")
        check_range("dropout_mean_s", self.dropout_mean_s, 1e-3, 600.0, "s")

    @property
    def period_s(self) -> float:
        """Seconds between fixes (``inf``: the start fix only)."""
        if self.fix_every_s is None:
            return 1.0 / self.rate_hz
        return self.fix_every_s if self.fix_every_s > 0.0 else math.inf


#: the distance of an outlier from the true pose, mm (uniform between the two)
OUTLIER_MM = (300.0, 2000.0)


class PoseStream:
    """The fixes of the true pose, noised, delayed, dropped and now and then an outlier
    (see :class:`PoseStreamConfig`).

    :meth:`sample` is called with the true pose at time ``t``; it returns the messages whose
    delivery time has come. :meth:`drop` loses every fix taken in a window (a tracking
    outage set by hand, e.g. a fault). Counts so far (:meth:`counts`): :attr:`taken` fixes
    the schedule held, :attr:`dropped` of them lost to an outage, :attr:`sent` delivered,
    :attr:`outliers` of those outliers. :attr:`dropouts` holds the random outages drawn so
    far, as (start_s, end_s)."""

    def __init__(self, config: PoseStreamConfig | None = None) -> None:
        self.config = c = config or PoseStreamConfig()
        self._rng = random.Random(c.seed)  # the noise alone: outliers and outages draw apart
        self._outlier_rng = random.Random(f"{c.seed}:outliers")
        self._dropout_rng = random.Random(f"{c.seed}:dropouts")
        self._period = c.period_s
        self._next_k = 0
        self._queue: deque[tuple[float, m.Pose, bool]] = deque()
        self._seq = 0
        self._drops: list[tuple[float, float]] = []
        self.dropouts: list[tuple[float, float]] = []
        self._open: list[tuple[float, float]] = []  # the outages not over yet
        self._next_dropout_s = self._dropout_gap()
        self.taken = 0
        self.sent = 0
        self.dropped = 0
        self.outliers = 0

    def drop(self, start_s: float, duration_s: float) -> None:
        self._drops.append((start_s, start_s + duration_s))

    def counts(self) -> dict[str, int]:
        """``taken``, ``sent``, ``dropped``, ``outliers`` (delivered) so far."""
        return {"taken": self.taken, "sent": self.sent, "dropped": self.dropped,
                "outliers": self.outliers}

    def _fix_time(self, k: int) -> float:
        return 0.0 if k == 0 else k * self._period

    def _dropout_gap(self) -> float:
        rate = self.config.dropouts_per_min / 60.0
        return self._dropout_rng.expovariate(rate) if rate > 0.0 else math.inf

    def _in_dropout(self, t_s: float) -> bool:
        """Whether a random outage covers ``t_s`` (outages drawn up to ``t_s`` first)."""
        while self._next_dropout_s <= t_s:
            start = self._next_dropout_s
            dur = self._dropout_rng.expovariate(1.0 / self.config.dropout_mean_s)
            self.dropouts.append((start, start + dur))
            self._open.append((start, start + dur))
            self._next_dropout_s = start + self._dropout_gap()
        self._open = [w for w in self._open if w[1] > t_s]  # fixes come in time order
        return any(a <= t_s < b for a, b in self._open)

    def sample(self, t_s: float, pose_mm_deg: tuple[float, float, float]) -> list[m.Pose]:
        c = self.config
        while self._fix_time(self._next_k) <= t_s + 1e-9:
            k, tk = self._next_k, self._fix_time(self._next_k)
            self._next_k += 1
            self.taken += 1
            if any(a <= tk < b for a, b in self._drops) or (k > 0 and self._in_dropout(tk)):
                self.dropped += 1
                continue
            x, y, th = pose_mm_deg  # the pose of this instant (fixes within one period)
            nx = x + self._rng.gauss(0.0, c.noise_mm) if c.noise_mm else x
            ny = y + self._rng.gauss(0.0, c.noise_mm) if c.noise_mm else y
            nth = th + (self._rng.gauss(0.0, c.noise_deg) if c.noise_deg else 0.0)
            outlier = (k > 0 and c.outlier_probability > 0.0
                       and self._outlier_rng.random() < c.outlier_probability)
            if outlier:
                r = self._outlier_rng.uniform(*OUTLIER_MM)
                a = self._outlier_rng.uniform(-math.pi, math.pi)
                nx, ny = x + r * math.cos(a), y + r * math.sin(a)
                nth = th + self._outlier_rng.uniform(-180.0, 180.0)
            msg = m.Pose(t_s=tk, x_mm=nx, y_mm=ny, theta_deg=_wrap(nth), seq=self._seq)
            self._seq += 1
            self._queue.append((tk + c.latency_s, msg, outlier))
        out = []
        while self._queue and self._queue[0][0] <= t_s + 1e-9:
            _, msg, outlier = self._queue.popleft()
            out.append(msg)
            self.outliers += int(outlier)
        self.sent += len(out)
        return out


def _wrap(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


class SimRobot:
    """Drives, body and pose stream of the simulated robot (see the module doc).

    Args:
        drives: the simulated drives, not yet started (their clock is the robot's clock).
        physics: the body (either world), at its start pose, with the drives' start angles.
        publish: called with each pose message when it is delivered.
        stream: the pose stream's settings.
        imu: the IMU node and what gives the world's reading after a step (None before
            the first), for a robot with an IMU.
    """

    def __init__(self, drives: SimDriveSet, physics: BodyWorld,
                 publish: Callable[[m.Pose], None], stream: PoseStreamConfig | None = None,
                 body_every: int = 1,
                 imu: tuple[SimImuNode, Callable[[], ImuSample | None]] | None = None) -> None:
        if not (isinstance(body_every, int) and body_every >= 1):
            raise SimulationError(f"body_every = {body_every!r}: must be an integer >= 1")
        self.drives = drives
        self.physics = physics
        self.body_every = body_every
        self._cycles = 0
        self._body_dt = 0.0
        self.imu = imu
        self.publish = publish
        self.poses = PoseStream(stream)
        self.t_s = 0.0
        self.published = 0
        self._stop = threading.Event()
        self._hand_joints()  # where the joints settled at the start

    # ------------------------------------------------------------------ lockstep
    def wait_answered(self, sync_count: int, answered: Callable[[int], Iterable[int]],
                      timeout_s: float = 2.0) -> None:
        """Wait until the drives have handled SYNC number ``sync_count`` and every drive
        that answered it at once (:meth:`SimDriveSet.answered_last_sync`) has been heard:
        ``answered(sync)`` gives the node ids the master has a TPDO from for that SYNC
        (:meth:`Cia402Master.answered`).

        Raises:
            LockstepError: naming what did not arrive within ``timeout_s`` of wall time.
        """
        deadline = time.monotonic() + timeout_s
        d = self.drives
        while d.sync_count < sync_count:
            if time.monotonic() > deadline:
                raise LockstepError(f"the simulated drives saw {d.sync_count} SYNCs, the "
                                    f"master sent {sync_count}: not within {timeout_s} s")
            time.sleep(0)
        imu = self.imu[0] if self.imu is not None else None
        waiting = d.answered_last_sync()[1]
        if imu is not None and imu.answering():
            while imu.sync_count < sync_count:  # it reads the SYNC after the drives
                if time.monotonic() > deadline:
                    raise LockstepError(f"the IMU node saw {imu.sync_count} SYNCs, the "
                                        f"master sent {sync_count}: not within {timeout_s} s")
                time.sleep(0)
            waiting.append(imu.node_id)
        while waiting:
            got = set(answered(sync_count))
            waiting = [n for n in waiting if n not in got]
            if not waiting:
                break
            if time.monotonic() > deadline:
                raise LockstepError(f"no TPDO from nodes {waiting} for SYNC {sync_count} "
                                    f"within {timeout_s} s")
            time.sleep(0)

    def step(self, t_s: float, dt_s: float) -> list[m.Pose]:
        """After the cycle at ``t_s`` (its SYNC answered): drives' timers at ``t_s``, the
        body moved to ``t_s + dt_s`` by the positions the drives reached (every
        ``body_every`` cycles, over their sum), poses published."""
        due = self.tick(t_s, dt_s)
        if due is not None:
            self.physics.step(due, self.drives.positions_rad())
            self.body_moved()
        return self.publish_at(t_s + dt_s)

    def tick(self, t_s: float, dt_s: float) -> float | None:
        """The first part of :meth:`step`: the drives' timers at ``t_s``; the length of the
        body's step due now (the sum of the cycles it covers), None when not due. A world
        that moves several robots' bodies at once (:class:`sim.mujoco_fleet.MujocoFleetWorld`)
        steps them with each robot's :meth:`SimDriveSet.positions_rad`, then each robot
        calls :meth:`body_moved` and :meth:`publish_at`."""
        self.drives.tick(t_s)
        if self.imu is not None:
            self.imu[0].tick(t_s)
        self._cycles += 1
        self._body_dt += dt_s
        if self._cycles % self.body_every:
            return None
        due, self._body_dt = self._body_dt, 0.0
        return due

    def body_moved(self) -> None:
        """After the body's step: what the joints reached and the IMU's reading, handed on."""
        self._hand_joints()
        self._hand_imu()

    def publish_at(self, t_s: float) -> list[m.Pose]:
        """The robot's time is now ``t_s``: publish the poses due."""
        self.t_s = t_s
        return self.publish_due()

    def _hand_joints(self) -> None:
        """What the joints reached in the step just made, to the drives (a world whose
        joints may lag their demand: the drives report it on the bus)."""
        reached = self.physics.joints_reached_rad()
        if reached is not None:
            self.drives.set_reached_rad(reached)

    def _hand_imu(self) -> None:
        """The world's IMU reading of the step just made, to the IMU node."""
        if self.imu is not None:
            node, reading = self.imu
            sample = reading()
            if sample is not None:
                node.set_reading(sample)

    def publish_due(self) -> list[m.Pose]:
        """Publish the poses whose delivery time has come at :attr:`t_s`."""
        out = self.poses.sample(self.t_s, self.physics.pose_mm_deg)
        for msg in out:
            self.publish(msg)
        self.published += len(out)
        return out

    # ------------------------------------------------------------------ wall clock
    def run_wall(self, period_s: float, duration_s: float | None = None,
                 on_step: Callable[[float], None] | None = None) -> None:
        """Sample the drives and move the body every ``period_s`` of wall time until
        :meth:`stop` (or ``duration_s``); the drives run on their own thread."""
        t0 = time.monotonic()
        k = 1
        while not self._stop.is_set():
            deadline = t0 + k * period_s
            left = deadline - time.monotonic()
            if left > 0:
                time.sleep(left)
            # the demand as the drives move it over their interpolation period, at the end
            # of this step (the drives' clock is the wall's)
            self.physics.step(period_s, self.drives.interpolated_rad(time.monotonic()))
            self._hand_joints()
            self._hand_imu()
            if self.imu is not None:
                self.imu[0].tick(time.monotonic())  # the drives' clock on the wall
            self.t_s = k * period_s
            self.publish_due()
            if on_step is not None:
                on_step(self.t_s)
            k += 1
            if duration_s is not None and self.t_s >= duration_s:
                break

    def stop(self) -> None:
        self._stop.set()
