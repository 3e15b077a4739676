"""Simulated CiA 402 servo drives that speak CANopen on a python-can bus.

:class:`SimDriveSet` puts one drive per joint of the robot description on a bus: each is a
:class:`~sim.drive_node.SimDrive` — a ``canopen.LocalNode`` (SDO server and object
dictionary from the drive's EDS) glued to a :class:`~sim.cia402.DriveCore` (state machine
and servo). What this module adds on the bus, per CiA 301 and CiA 402:

- NMT: boot-up on start and after reset node / reset communication, pre-operational,
  operational, stopped; PDOs only in operational.
- Heartbeat producer (0x1017) and consumer of the master's heartbeat (0x1016): when the
  master falls silent the drive sends EMCY 0x8130 and applies 0x6007 (default quick stop).
- RPDO1 (0x200+id: controlword u16, target position i32) latched, applied at SYNC (0x080);
  TPDO1 (0x180+id: statusword u16, position actual i32) sent on every SYNC.
- Bad frames never crash a drive and never move a joint past its limit: an RPDO of the
  wrong length is dropped and answered by EMCY 0x8210; an out-of-range target is clamped
  to 0x607D (statusword bit 11); frames with ids no drive listens to are counted.
- Strict by default (``strict=True``): PDO mapping only by the CiA 301 procedure, the
  standard SDO abort code for each violation, and operation enabled only when the PDOs and
  the mode are as required (:mod:`sim.strict_drive`); a SYNC whose length disagrees with
  the SYNC counter overflow 0x1019 (no byte when 0, one byte otherwise) is answered by EMCY
  0x8240 once and still acted on. ``strict=False`` is the lenient drive of the
  fault-injection tests: it takes the PDO layout of docs/design.md#the-servo-bus written
  in any order.
- SYNC counter (0x1019 > 0): the drive keeps the counter byte of each SYNC and, where
  TPDO1 maps 0x2001, sends it back in the TPDO that answers that SYNC.

Time: the set reads its clock only to stamp frame arrivals; :meth:`SimDriveSet.tick` is
handed ``t`` on the same clock (``run`` calls it from a thread with ``time.monotonic``;
tests can step it by hand). Motion advances by the interpolation period 0x60C2 at every
SYNC, so the servo dynamics do not depend on wall-clock jitter; only braking while SYNC
is absent uses elapsed ``t``.

Fault injection: :meth:`~SimDriveSet.kill`, :meth:`~SimDriveSet.revive`,
:meth:`~SimDriveSet.drop`, :meth:`~SimDriveSet.delay`, :meth:`~SimDriveSet.raise_fault`,
or text commands through :meth:`~SimDriveSet.inject` (what ``snakectl can sim-drives``
reads on its standard input).

Errors: :class:`~drivers.errors.BusConfigError` for a bad injection command.
"""

from __future__ import annotations

import heapq
import os
import random
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterable

import can
import canopen
import numpy as np

from drivers.can_dispatch import install as install_dispatch
from drivers.can_dispatch import send_frame
from drivers.errors import BusConfigError
from gaits.robot import Robot
from sim.cia402 import (
    EMCY_PDO_LENGTH,
    ERR_COMMUNICATION,
    ERR_GENERIC,
    DriveState,
    ServoParams,
)
from sim.drive_node import (
    EMCY_STRUCT,
    FRAME_KINDS,
    NMT_COMMAND_STATES,
    NMT_INITIALISING,
    NMT_OPERATIONAL,
    NMT_PRE_OPERATIONAL,
    NMT_STOPPED,
    Injection,
    SimDrive,
)
from sim.strict_drive import EMCY_SYNC_LENGTH


class SimDriveSet:
    """The simulated drives of every joint of ``robot`` on one bus.

    Args:
        bus: an open python-can bus (from :func:`drivers.canbus.open_bus`); closed by
            :meth:`close`.
        robot: node ids, names, limits and encoder resolution come from here.
        eds_path: the drive's EDS (``config/snake_servo.eds``).
        tau_s: lag of the servo's position loop.
        clock: stamps frame arrivals; the ``t`` given to :meth:`tick` must be on it.
        node_ids: simulate only these nodes (default: every joint's).
        strict: drives that follow CiA 301/402 to the letter (see the module doc); False
            for the lenient drive.
    """

    def __init__(self, bus: can.BusABC, robot: Robot, eds_path: str | os.PathLike[str], *,
                 tau_s: float = 0.02, clock: Callable[[], float] = time.monotonic,
                 node_ids: Iterable[int] | None = None, seed: int = 0,
                 strict: bool = True) -> None:
        self.robot = robot
        self._clock = clock
        self._lock = threading.RLock()
        self._rng = random.Random(seed)
        self._pending: list[tuple[float, int, int, bytes]] = []
        self._seq = 0
        self.sync_count = 0
        self._answered: list[int] = []  # the nodes that answered the last SYNC at once
        self.counts: Counter[str] = Counter()
        self.unknown_ids: Counter[int] = Counter()
        wanted = set(node_ids) if node_ids is not None else None
        scale = robot.counts_per_rev / (2.0 * np.pi)
        lows = robot.rad_to_counts(-robot.position_limits_rad)
        highs = robot.rad_to_counts(robot.position_limits_rad)
        self.drives: dict[int, SimDrive] = {}
        for j in robot.joints:
            if wanted is not None and j.node_id not in wanted:
                continue
            ends = sorted((int(lows[j.index - 1]), int(highs[j.index - 1])))
            params = ServoParams(
                v_max=j.limits.velocity_rad_s * scale,
                a_max=j.limits.acceleration_rad_s2 * scale,
                qs_decel=2.0 * j.limits.acceleration_rad_s2 * scale,
                tau_s=tau_s,
                min_counts=ends[0], max_counts=ends[1],
            )
            drive = SimDrive(j.node_id, j.name, os.fspath(eds_path), params, strict=strict)
            drive.core.position = float(j.zero_offset_counts)
            drive.core.target = drive.core.position
            self.drives[j.node_id] = drive
        if wanted is not None and wanted - set(self.drives):
            raise BusConfigError(
                f"node ids {sorted(wanted - set(self.drives))}: not joints of robot "
                f"{robot.name!r} (its node ids: {[j.node_id for j in robot.joints]})")
        self._known = {0x000, 0x080} | {d.node_id + b for d in self.drives.values()
                                        for b in (0x200, 0x600)}
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.1  # recv timeout of the notifier: quick disconnect
        # the frames to their handlers by id, those with ids no simulated node uses counted
        install_dispatch(self.network, self._known, self._count_unknown)
        for d in self.drives.values():
            self.network.add_node(d.node)
            self.network.unsubscribe(0, d.node.nmt.on_command)
            self.network.unsubscribe(d.node.sdo.rx_cobid, d.node.sdo.on_request)
            self.network.subscribe(d.node.sdo.rx_cobid, self._sdo_handler(d))
            self.network.subscribe(0x200 + d.node_id, self._on_rpdo)
        self.network.subscribe(0x000, self._on_nmt)
        for producer in range(1, 128):  # heartbeat consumers (0x1016) may watch any node
            if producer not in self.drives:
                self.network.subscribe(0x700 + producer, self._on_heartbeat)
        self.network.subscribe(0x080, self._on_sync)
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def share_ids(self, can_ids: Iterable[int]) -> None:
        """Frame ids another simulated node on this network listens to (the IMU's SDO
        requests): not counted as unknown."""
        self._known |= set(can_ids)

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> SimDriveSet:
        """Connect to the bus and power the drives on: each sends its boot-up."""
        self.network.connect()
        with self._lock:
            for d in self.drives.values():
                self._boot(d)
        return self

    def run(self, period_s: float = 0.002) -> SimDriveSet:
        """Call :meth:`tick` from a daemon thread every ``period_s`` on the set's clock."""
        def loop() -> None:
            while not self._stop.wait(period_s):
                self.tick(self._clock())

        self._thread = threading.Thread(target=loop, name="sim-drives", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
        self.network.disconnect()

    def __enter__(self) -> SimDriveSet:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ what the robot sees
    def positions_counts(self) -> np.ndarray:
        """Position demand of every simulated drive, joint order (float counts): where the
        joint is asked to be; its position actual too unless the world hands the joints'
        readings back (:meth:`set_reached_rad`)."""
        with self._lock:
            return np.array([d.core.position for d in self.drives.values()])

    def set_reached_rad(self, q_rad: np.ndarray) -> None:
        """What the joints' encoders read (rad, joint order), from a world whose joints
        may lag or stall: each drive's position actual (0x6064) and following error from
        now on (:attr:`sim.cia402.DriveCore.measured`)."""
        counts = self.robot.rad_to_counts(q_rad)
        with self._lock:
            for j in self.robot.joints:
                d = self.drives.get(j.node_id)
                if d is not None:
                    d.core.measured = float(counts[j.index - 1])

    def positions_rad(self) -> np.ndarray:
        """Joint angles the drives actually reached (rad), through the robot description.

        Raises:
            BusConfigError: only some joints are simulated (use :meth:`positions_counts`).
        """
        self._require_every_joint("positions_rad")
        return self.robot.counts_to_rad(self.positions_counts())

    def _require_every_joint(self, what: str) -> None:
        """Raises BusConfigError unless every joint of the robot is simulated (``what``:
        the method that needs them all, named in the error)."""
        if len(self.drives) != self.robot.joint_count:
            raise BusConfigError(
                f"{what} needs every joint simulated: {len(self.drives)} of "
                f"{self.robot.joint_count} are (nodes {sorted(self.drives)})")

    def interpolated_rad(self, t: float) -> np.ndarray:
        """The joints' demand (rad) at ``t`` on the set's clock as a CSP drive moves it: from
        where it stood at the last SYNC to where that SYNC's step took it, linearly over the
        interpolation period (0x60C2), then held. Each simulated drive makes its period's
        move at the SYNC (:meth:`positions_rad`, what lockstep steps a body by over the
        period after it); a body stepped on the wall clock more often than the SYNCs come
        would otherwise see every period's motion as a jump at the SYNC and stand still
        until the next (at 20 Hz, 50 ms of motion in one 10 ms body step: the crawl made a
        fraction of its speed and wandered).

        Raises:
            BusConfigError: only some joints are simulated.
        """
        self._require_every_joint("interpolated_rad")
        with self._lock:
            out = []
            for d in self.drives.values():
                pos, start, t0 = d.core.position, d.sync_from, d.sync_t
                if start is None or t0 is None or d.last_motion_t != t0 or t >= t0 + d.dt:
                    out.append(pos)  # a period done, no SYNC yet, or moved since (braking)
                else:
                    f = max(t - t0, 0.0) / d.dt
                    out.append(start + (pos - start) * f)
        return self.robot.counts_to_rad(np.array(out))

    def states(self) -> dict[int, DriveState]:
        with self._lock:
            return {n: d.core.state for n, d in self.drives.items()}

    def report(self) -> dict[str, object]:
        """Counters of the set and of each drive (bad frames, clamps, faults, SYNCs)."""
        with self._lock:
            return {
                "sync": self.sync_count,
                "counts": dict(self.counts),
                "unknown_ids": {f"0x{k:03X}": v for k, v in sorted(self.unknown_ids.items())},
                "nodes": {
                    n: {"state": d.core.state.name.lower(), "nmt": d.nmt,
                        "strict": d.strict, "enable_refused": d.core.refusal,
                        "position_counts": round(d.core.actual),
                        "clamped_targets": d.core.clamped_targets, **dict(d.counts)}
                    for n, d in self.drives.items()
                },
            }

    def answering_nodes(self) -> list[int]:
        """Node ids that answer every SYNC with a TPDO right away: operational, TPDO on,
        and not silenced, delayed or dropping TPDOs by fault injection."""
        with self._lock:
            return [n for n, d in self.drives.items() if self._answers(d)]

    def answered_last_sync(self) -> tuple[int, list[int]]:
        """The number of the last SYNC the drives handled and the node ids that answered it
        with a TPDO right away (:meth:`answering_nodes` as it was then): what a lockstep
        harness waits for. Asked after the SYNC, :meth:`answering_nodes` may already count
        a node the master's recovery (on a thread of its own) started since, which did not
        answer that SYNC."""
        with self._lock:
            return self.sync_count, list(self._answered)

    @staticmethod
    def _answers(d: SimDrive) -> bool:
        return (not d.inj.dead and d.nmt == NMT_OPERATIONAL and d.tpdo_enabled
                and d.inj.delay_s == 0.0
                and not ("tpdo" in d.inj.drop and d.inj.drop_probability > 0))

    # ------------------------------------------------------------------ fault injection
    def _drive(self, node_id: int) -> SimDrive:
        try:
            return self.drives[node_id]
        except KeyError:
            raise BusConfigError(f"node {node_id}: not simulated here "
                                 f"(nodes: {sorted(self.drives)})") from None

    def kill(self, node_id: int) -> None:
        """The node falls silent: no heartbeat, no PDO, no SDO answer, no EMCY."""
        with self._lock:
            self._drive(node_id).inj.dead = True

    def revive(self, node_id: int) -> None:
        """Power the node on again: it boots (boot-up frame) into pre-operational."""
        with self._lock:
            d = self._drive(node_id)
            d.inj = Injection()
            d.core.state = DriveState.NOT_READY
            self._boot(d)

    def drop(self, node_id: int, kinds: Iterable[str] | None = None,
             probability: float = 1.0) -> None:
        """Drop the node's outgoing frames of ``kinds`` (default all) with ``probability``."""
        ks = set(kinds) if kinds is not None else set(FRAME_KINDS)
        bad = ks - set(FRAME_KINDS)
        if bad or not 0.0 <= probability <= 1.0:
            raise BusConfigError(f"drop {sorted(bad) or probability!r}: kinds must be among "
                                 f"{FRAME_KINDS}, probability in [0, 1]")
        with self._lock:
            d = self._drive(node_id)
            d.inj.drop, d.inj.drop_probability = ks, probability

    def delay(self, node_id: int, seconds: float) -> None:
        """Delay every outgoing TPDO, heartbeat and EMCY of the node by ``seconds``."""
        if not 0.0 <= seconds <= 10.0:
            raise BusConfigError(f"delay = {seconds!r} s: must lie in [0, 10] s")
        with self._lock:
            self._drive(node_id).inj.delay_s = seconds

    def raise_fault(self, node_id: int, code: int = 0x5530) -> None:
        """Fault the drive as if its hardware had (default EMCY 0x5530, device hardware)."""
        with self._lock:
            d = self._drive(node_id)
            d.core.raise_fault(code, ERR_GENERIC)
            self._flush_emcy(d)

    def inject(self, line: str) -> str:
        """Apply one text command: ``kill N``, ``revive N``, ``drop N [KIND…]``,
        ``delay N SECONDS``, ``fault N [CODE]``, ``clear N``; returns what was done."""
        words = line.split()
        try:
            cmd, node = words[0], int(words[1], 0)
            if cmd == "kill":
                self.kill(node)
            elif cmd == "revive":
                self.revive(node)
            elif cmd == "drop":
                self.drop(node, words[2:] or None)
            elif cmd == "delay":
                self.delay(node, float(words[2]))
            elif cmd == "fault":
                self.raise_fault(node, int(words[2], 0) if len(words) > 2 else 0x5530)
            elif cmd == "clear":
                with self._lock:
                    self._drive(node).inj = Injection()
            else:
                raise ValueError(cmd)
        except (IndexError, ValueError):
            raise BusConfigError(
                f"fault command {line.strip()!r}: expected kill N | revive N | "
                f"drop N [tpdo|heartbeat|emcy|bootup …] | delay N SECONDS | fault N [CODE] | "
                f"clear N") from None
        return f"{cmd} {node}"

    # ------------------------------------------------------------------ time
    def tick(self, t: float) -> None:
        """Heartbeats due at ``t``, master-heartbeat timeouts, delayed frames, braking."""
        with self._lock:
            for d in self.drives.values():
                if d.inj.dead or d.nmt == NMT_INITIALISING:
                    continue
                if d.heartbeat_s > 0 and t >= d.next_heartbeat_t:
                    d.next_heartbeat_t = max(d.next_heartbeat_t + d.heartbeat_s, t)
                    self._send(d, "heartbeat", 0x700 + d.node_id, bytes([d.nmt]))
                if (d.consumer_timeout_s > 0 and d.last_master_hb_t is not None
                        and t - d.last_master_hb_t > d.consumer_timeout_s):
                    d.last_master_hb_t = None
                    d.counts["master_heartbeat_lost"] += 1
                    d.core.communication_lost()
                    self._flush_emcy(d)
                if d.core.state in (DriveState.QUICK_STOP_ACTIVE,
                                    DriveState.FAULT_REACTION_ACTIVE):
                    last = d.last_motion_t if d.last_motion_t is not None else t
                    if t - last > 3 * d.dt:  # no SYNC: the drive brakes on its own
                        d.core.step(min(t - last, 0.05))
                        d.last_motion_t = t
                        self._flush_emcy(d)
            while self._pending and self._pending[0][0] <= t:
                _, _, can_id, data = heapq.heappop(self._pending)
                send_frame(self.network, can_id, data)

    # ------------------------------------------------------------------ frames
    def _send(self, d: SimDrive, kind: str, can_id: int, data: bytes) -> None:
        inj = d.inj
        if inj.dead:
            return
        if kind in inj.drop and self._rng.random() < inj.drop_probability:
            d.counts[f"dropped_{kind}"] += 1
            return
        if inj.delay_s > 0:
            self._seq += 1
            heapq.heappush(self._pending, (self._clock() + inj.delay_s, self._seq, can_id, data))
            return
        send_frame(self.network, can_id, data)

    def _flush_emcy(self, d: SimDrive) -> None:
        for code, register, extra in d.core.emcy_out:
            self._send(d, "emcy", 0x080 + d.node_id, EMCY_STRUCT.pack(code, register, extra))
        d.core.emcy_out.clear()

    def _count_unknown(self, msg: can.Message) -> None:
        """A frame no simulated drive listens to, counted by id unless another node's
        (heartbeats, EMCYs, TPDOs and SDO answers are the master's and the other nodes')."""
        cid = msg.arbitration_id
        if not 0x700 <= cid <= 0x77F and not 0x080 < cid <= 0x0FF \
                and not 0x180 <= cid <= 0x1FF and not 0x580 <= cid <= 0x5FF:
            self.unknown_ids[cid] += 1

    def _boot(self, d: SimDrive) -> None:
        d.nmt = NMT_INITIALISING
        d.core.power_on()
        self._send(d, "bootup", 0x700 + d.node_id, b"\x00")
        d.nmt = NMT_PRE_OPERATIONAL

    def _sdo_handler(self, d: SimDrive) -> Callable[[int, bytearray, float], None]:
        def on_request(can_id: int, data: bytearray, timestamp: float) -> None:
            if d.inj.dead or d.nmt == NMT_STOPPED:
                return
            if len(data) != 8:
                self.counts["bad_length"] += 1
                return
            with self._lock:
                d.node.sdo.on_request(can_id, data, timestamp)
        return on_request

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) != 2:
            self.counts["bad_length"] += 1
            return
        cmd, target = data[0], data[1]
        with self._lock:
            for d in self.drives.values():
                if d.inj.dead or target not in (0, d.node_id):
                    continue
                if cmd in NMT_COMMAND_STATES:
                    d.nmt = NMT_COMMAND_STATES[cmd]
                elif cmd in (0x81, 0x82):  # reset node, reset communication
                    d.load_defaults(comm_only=cmd == 0x82)
                    if cmd == 0x81:
                        d.core.state = DriveState.NOT_READY
                    self._boot(d)
                else:
                    self.counts["bad_nmt_command"] += 1

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) != 1:
            self.counts["bad_length"] += 1
            return
        producer = can_id - 0x700
        now = self._clock()
        with self._lock:
            for d in self.drives.values():
                if d.consumer_master_id == producer and d.consumer_timeout_s > 0:
                    d.last_master_hb_t = now

    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        d = self.drives[can_id - 0x200]
        with self._lock:
            if d.inj.dead or d.nmt != NMT_OPERATIONAL or not d.rpdo_enabled:
                return
            if len(data) != d.rpdo_size():
                d.counts["bad_rpdo_length"] += 1
                extra = bytes([len(data)]) + bytes(4)  # manufacturer field: the length received
                self._send(d, "emcy", 0x080 + d.node_id, EMCY_STRUCT.pack(
                    EMCY_PDO_LENGTH, ERR_GENERIC | ERR_COMMUNICATION, extra))
                return
            cw, target = d.unpack_rpdo(data)
            p = d.core.params
            if target is not None and not p.min_counts <= target <= p.max_counts:
                d.core.clamped_targets += 1
            d.rpdo = (cw, target)

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) > 1:
            self.counts["bad_length"] += 1
            return
        now = self._clock()
        with self._lock:
            self.sync_count += 1
            self._answered = [n for n, d in self.drives.items() if self._answers(d)]
            for d in self.drives.values():
                if d.inj.dead or d.nmt != NMT_OPERATIONAL:
                    continue
                c = d.core
                self._sync_counter(d, data)
                if d.rpdo is not None:
                    cw, target = d.rpdo
                    if cw is not None:
                        c.controlword(cw)
                    if target is not None:
                        c.set_target(target)
                d.sync_from = c.position
                c.step(d.dt)
                d.last_motion_t = d.sync_t = now
                if c.emcy_out:
                    self._flush_emcy(d)
                if d.tpdo_enabled:
                    self._send(d, "tpdo", 0x180 + d.node_id, d.pack_tpdo())

    def _sync_counter(self, d: SimDrive, data: bytearray) -> None:
        """Keep the SYNC's counter byte; a strict drive reports a length that disagrees
        with 0x1019 (CiA 301: EMCY 0x8240), once until the SYNC is right again."""
        expected = 1 if d.sync_overflow else 0
        d.sync_counter = data[0] if len(data) == 1 else 0
        if len(data) == expected:
            d.sync_length_reported = False
        elif d.strict and not d.sync_length_reported:
            d.sync_length_reported = True
            d.counts["bad_sync_length"] += 1
            self._send(d, "emcy", 0x080 + d.node_id, EMCY_STRUCT.pack(
                EMCY_SYNC_LENGTH, ERR_GENERIC | ERR_COMMUNICATION, bytes([len(data)]) + bytes(4)))
