"""CANopen master for the robot's CiA 402 servo drives, cyclic like a ros2_control hardware.

Bring-up (:meth:`Cia402Master.bring_up`, blocking, once): NMT reset communication, wait for
the boot-up of every joint's node (a timeout names the missing ones), SDO configuration of
each drive (CSP mode 0x6060 = 8, quick stop on communication loss 0x6007 and after a quick
stop 0x605A, interpolation period 0x60C2, software position limits 0x607D from the robot
description, following-error window 0x6065/0x6066, RPDO1/TPDO1 mapping by the CiA 301
procedure and transmission type 1, heartbeat producer 0x1017, master-heartbeat consumer
0x1016, read back), NMT start. Every SDO answer is checked; an abort names node, index,
subindex and the abort code's meaning (:mod:`drivers.cia402_sdo`). With
``MasterConfig.sync_counter_overflow`` the SYNC carries a counter and TPDO1 echoes it:
:attr:`BusState.tpdo_sync` is then the SYNC each TPDO answered, exactly.

Cycle (the daemon calls these every control period, ``t`` on the master's clock):

- :meth:`read(t) <Cia402Master.read>` → :class:`BusState`: positions (rad), statuswords
  and CiA 402 states from the TPDOs of the last SYNC; heartbeat monitoring (a node silent
  longer than the timeout is declared lost and named); EMCYs decoded.
- :meth:`write(t, targets_rad) <Cia402Master.write>`: one RPDO1 per node (controlword and
  target), the master's heartbeat when due, then SYNC.

The master's own state (:class:`MasterState`): ``drives_disabled`` after bring-up (states
readable, targets refused: drives held disabled), ``enabling`` (controlwords walk each
drive to operation enabled, targets = actual positions), ``drives_enabled`` (targets
pass), ``disabling`` (back down to switch on disabled), ``halted`` (a node lost or faulted:
the others are quick-stopped, targets refused, the reason names the node) until
:meth:`fault_reset`, ``shut_down`` after :meth:`shutdown`. These are the master's words,
not the daemon lifecycle's (``inactive``, ``active``, ``fault``...), which sits above it.

Radians ↔ counts only through the robot description. Targets are clamped to the joint
limits before they are sent; each clamp is counted per joint. Received frames of the wrong
length or with ids no configured node uses are dropped and counted (:meth:`report`); every
EMCY is decoded into :attr:`events`, and any but "PDO length error" (0x8210) faults the
master while it is enabling or active.

Configuration values: :mod:`drivers.cia402_config`; the SDO configuration of one drive:
:mod:`drivers.cia402_sdo`; the master's state, per-node records, :class:`BusState` and
:class:`BusEvent`: :mod:`drivers.cia402_master_state`.

Errors: :class:`~drivers.errors.BootUpError`, :class:`~drivers.errors.NodeConfigError`,
:class:`~drivers.errors.TargetError`; :class:`~drivers.errors.BusConfigError` from
:class:`MasterConfig`.
"""

from __future__ import annotations

import functools
import math
import os
import struct
import threading
import time
from collections import Counter, deque
from collections.abc import Callable

import can
import canopen
import numpy as np
from canopen.emcy import EmcyError
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from drivers.can_dispatch import install as install_dispatch
from drivers.cia402 import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_OPERATION,
    CW_QUICK_STOP,
    DriveState,
    controlword_toward_disabled,
    controlword_toward_enabled,
    decode_state,
)
from drivers.cia402_bringup import BringUpMixin
from drivers.cia402_config import MasterConfig
from drivers.cia402_master_state import (
    BusEvent,
    BusState,
    MasterState,
    NodeRecord,
    describe_emcy,
)
from drivers.eds import object_dictionary
from drivers.errors import TargetError
from drivers.imu_client import ImuClient
from gaits.robot import Robot

_PDO = struct.Struct("<Hi")
_PDO_COUNTED = struct.Struct("<HiB")  # TPDO1 with the SYNC counter (0x2001) mapped third
_EMCY = struct.Struct("<HB5s")

__all__ = ["Cia402Master"]

#: a statusword's state (:func:`decode_state`, a pure function of its 16 bits), looked up
_state_of = functools.lru_cache(maxsize=None)(decode_state)

#: the states in which the drives are powered or being powered: a node lost, rebooted or
#: faulted then halts the master
_DRIVING = (MasterState.ENABLING, MasterState.DRIVES_ENABLED)

class Cia402Master(BringUpMixin):
    """The CANopen master of the robot's drives (see the module docstring).

    Args:
        bus: an open python-can bus (:func:`drivers.canbus.open_bus`); :meth:`close`
            shuts it down.
        robot: node ids, joint names, limits, encoder zero/direction/resolution.
        eds_path: the drives' EDS (``config/snake_servo.eds``).
        config: rate and timeouts.
        clock: stamps frame arrivals and paces the blocking helpers; every ``t`` handed
            to :meth:`read` and :meth:`write` must be on this clock.
        sleep: how the blocking helpers wait (tests may step a simulated clock instead).
        imu_eds: the IMU's EDS, for a robot with an IMU (default: ``imu.eds`` beside
            ``eds_path``); the IMU is then brought up and read (:attr:`imu`,
            :mod:`drivers.imu_client`).
    """

    def __init__(self, bus: can.BusABC, robot: Robot, eds_path: str | os.PathLike[str],
                 config: MasterConfig | None = None, *,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 imu_eds: str | os.PathLike[str] | None = None) -> None:
        self.robot = robot
        self.config = config or MasterConfig(rate_hz=robot.control_rate_hz)
        self._clock = clock
        self._sleep = sleep
        self._lock = threading.Lock()
        eds = os.fspath(eds_path)
        self.nodes = [NodeRecord(j.index - 1, j.node_id, j.name,
                                 canopen.RemoteNode(j.node_id, object_dictionary(eds, j.node_id)))
                      for j in robot.joints]
        self._by_id = {n.id: n for n in self.nodes}
        self.state = MasterState.DRIVES_DISABLED
        self.fault: str | None = None
        self.events: deque[BusEvent] = deque(maxlen=1000)
        self.counts: Counter[str] = Counter()
        self.bad_frames: Counter[int] = Counter()  # by CAN id: wrong length
        self.unknown_ids: Counter[int] = Counter()
        self.clamped = np.zeros(robot.joint_count, dtype=np.int64)
        self.sync_count = 0
        self._counter_n = self.config.sync_counter_overflow  # 0: SYNC without a counter
        self._counter = 0  # counter byte of the last SYNC sent (1..n)
        self._tpdo = _PDO_COUNTED if self._counter_n else _PDO
        self._sync_t = 0.0
        self._cycle_seen = 0
        self.latencies_s: deque[float] = deque(maxlen=100_000)  # SYNC → last TPDO
        self._next_master_hb = -math.inf
        self.last_send_ok = True  # the last cycle reached the bus
        self._targets = np.zeros(robot.joint_count, dtype=np.int64)
        self._lo = np.minimum(robot.rad_to_counts(-robot.position_limits_rad),
                              robot.rad_to_counts(robot.position_limits_rad))
        self._hi = np.maximum(robot.rad_to_counts(-robot.position_limits_rad),
                              robot.rad_to_counts(robot.position_limits_rad))
        self._limits_rad = robot.position_limits_rad
        self._rpdo_ids = [0x200 + n.id for n in self.nodes]
        # The cycle's frames, built once: each cycle packs its controlwords and targets into
        # these buffers and sends them (python-can's send copies what it queues or turns it
        # into bytes before it returns, and the lockstep bus hands every receiver a copy).
        # ``_tx_lock`` keeps one write's packing and sending together.
        self._tx_lock = threading.Lock()
        self._rpdo_msgs = [can.Message(arbitration_id=i, data=bytes(_PDO.size),
                                       is_extended_id=False) for i in self._rpdo_ids]
        self._sync_msg = can.Message(arbitration_id=0x080, is_extended_id=False,
                                     data=bytes(1 if self.config.sync_counter_overflow else 0))
        self._master_hb_msg = can.Message(arbitration_id=0x700 + self.config.master_node_id,
                                          data=b"\x05", is_extended_id=False)
        self._known = {b + n.id for n in self.nodes for b in (0x080, 0x180, 0x580, 0x700)}
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.1  # recv timeout of the notifier: quick disconnect
        # the frames to their handlers by id, those with ids no node uses counted
        install_dispatch(self.network, self._known, self._count_unknown)
        for n in self.nodes:
            n.remote.sdo.RESPONSE_TIMEOUT = self.config.sdo_timeout_s
            self.network.add_node(n.remote)
            # this master decodes heartbeats and EMCYs itself, after checking their length
            self.network.unsubscribe(0x700 + n.id, n.remote.nmt.on_heartbeat)
            self.network.unsubscribe(0x080 + n.id, n.remote.emcy.on_emcy)
            self.network.subscribe(0x700 + n.id, self._on_heartbeat)
            self.network.subscribe(0x080 + n.id, self._on_emcy)
            self.network.subscribe(0x180 + n.id, self._on_tpdo)
        self.imu: ImuClient | None = None
        if robot.imu is not None:
            self.imu = ImuClient(self.network, robot.imu,
                                 imu_eds or os.path.join(os.path.dirname(eds), "imu.eds"),
                                 clock, lambda: self.sync_count, self._bad)
            self._known |= self.imu.ids  # in place: the dispatch holds this set
        self.network.connect()

    def answered(self, sync: int) -> tuple[int, ...]:
        """Node ids whose TPDO answering SYNC number ``sync`` has arrived (a lockstep
        harness waits for the nodes it expects; :attr:`sync_count` is the last sent)."""
        with self._lock:
            ids = tuple(n.id for n in self.nodes if n.tpdo_seen_sync == sync)
        return ids + ((self.imu.id,) if self.imu is not None and self.imu.answered(sync)
                      else ())

    # ================================================================== lifecycle
    def enable(self) -> None:
        """Walk every drive to operation enabled over the next cycles (refused in fault)."""
        with self._lock:
            if self.state is MasterState.DRIVES_DISABLED:
                self.state = MasterState.ENABLING

    def disable(self) -> None:
        """Walk every drive down to switch on disabled over the next cycles; the master
        is inactive again once they are there (faulted drives stay faulted until the next
        :meth:`enable`, which resets them)."""
        with self._lock:
            if self.state in _DRIVING:
                self.state = MasterState.DISABLING

    def quick_stop(self, reason: str = "quick stop requested") -> None:
        """Quick-stop every drive now; the master enters fault with ``reason``."""
        with self._lock:
            self._enter_fault(self._clock(), None, reason)

    def fault_reset(self) -> bool:
        """Leave fault: reset faulted drives and re-enable them over the next cycles.

        Returns False, and stays in fault, while a node is silent or not NMT operational
        (a node that rebooted has lost its configuration: run :meth:`bring_up` again).
        """
        t = self._clock()
        with self._lock:
            if self.state is not MasterState.HALTED:
                return self.state in _DRIVING
            silent = [n for n in self.nodes
                      if n.last_hb is None or t - n.last_hb > self.config.heartbeat_timeout_s
                      or n.nmt not in (None, 0x05)]  # None: no heartbeat yet since start
            if silent:
                return False
            for n in self.nodes:
                n.lost = False
            self.fault = None
            self.state = MasterState.ENABLING
            self.events.append(BusEvent(t, None, "recovered", "fault reset: re-enabling"))
            return True

    def run_until(self, done: Callable[[BusState], bool], timeout_s: float,
                  targets_rad: np.ndarray | None = None) -> BusState:
        """Run read/write cycles at the configured rate until ``done(state)`` or timeout.

        A blocking helper for tools, examples and tests; the daemon calls read/write itself.
        Returns the last :class:`BusState` (check it: the timeout does not raise).
        """
        period = self.config.period_s
        t0 = self._clock()
        k = 0
        while True:
            t = self._clock()
            st = self.read(t)
            if done(st) or t - t0 > timeout_s:
                return st
            self.write(t, targets_rad)
            k += 1
            self._sleep(max(0.0, t0 + k * period - self._clock()))

    def enable_and_wait(self, timeout_s: float = 2.0) -> BusState:
        """:meth:`enable`, then cycle until active (or fault, or timeout)."""
        self.enable()
        done = (MasterState.DRIVES_ENABLED, MasterState.HALTED)
        return self.run_until(lambda s: s.master_state in done, timeout_s)

    def shutdown(self, timeout_s: float = 1.0) -> None:
        """Orderly stop: drives to switch on disabled, heartbeat consumers off, NMT pre-op."""
        with self._lock:
            if self.state is not MasterState.SHUT_DOWN:
                self.state = MasterState.DISABLING
        self.run_until(lambda s: all(x in (DriveState.SWITCH_ON_DISABLED, DriveState.FAULT)
                                     or n.lost for x, n in zip(s.drive_states, self.nodes,
                                                               strict=True)), timeout_s)
        self.network.nmt.send_command(0x80)  # enter pre-operational: PDOs off
        for n in self.nodes:
            if not n.lost:
                try:
                    n.remote.sdo[0x1016][1].raw = 0
                except (SdoAbortedError, SdoCommunicationError):
                    pass  # the node keeps its consumer; it will quick-stop, which is safe
        with self._lock:
            self.state = MasterState.SHUT_DOWN

    def close(self) -> None:
        """Disconnect from the bus (no frames are sent: use :meth:`shutdown` first)."""
        self.network.disconnect()

    def __enter__(self) -> Cia402Master:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ================================================================== cycle
    def read(self, t: float) -> BusState:
        """The drives' state at ``t``: TPDO data, lost nodes, EMCYs (see the module doc)."""
        cfg = self.config
        with self._lock:
            for n in self.nodes:
                if (not n.lost and n.last_hb is not None and self.state is not MasterState.SHUT_DOWN
                        and t - n.last_hb > cfg.heartbeat_timeout_s):
                    n.lost = True
                    msg = (f"node {n.id} ({n.joint}) lost: no heartbeat for "
                           f"{t - n.last_hb:.3f} s > timeout {cfg.heartbeat_timeout_s:g} s")
                    if self.bus_failed():  # not one node: the bus itself
                        msg = f"CAN bus lost (sending or receiving failed); {msg}"
                    self.events.append(BusEvent(t, n.id, "lost", msg))
                    self._enter_fault(t, n.id, msg)

                for e in n.emcy:
                    text = (f"node {n.id} ({n.joint}) EMCY 0x{e.code:04X} "
                            f"{describe_emcy(e.code)}, error register 0x{e.register:02X}"
                            + (f", data {e.data.hex()}" if any(e.data) else ""))
                    if e.code == 0x8611:  # this drive puts the error (counts, i32) in data
                        fe = int.from_bytes(e.data[:4], "little", signed=True)
                        text += f" (following error {fe} counts)"
                    self.events.append(BusEvent(t, n.id, "emcy", text))
                    # 0x8210: the drive dropped a malformed RPDO someone sent and kept its
                    # last target; reported and counted, not a reason to stop the robot
                    if e.code & 0xFF00 and self.state in _DRIVING and e.code != 0x8210:
                        self._enter_fault(t, n.id, text)
                n.emcy.clear()
            imu = None
            if self.imu is not None:  # a lost IMU is named, never a fault
                imu, event = self.imu.read(t, cfg.heartbeat_timeout_s)
                if event is not None:
                    self.events.append(event)
            # one pass over the nodes, on plain Python values (the read runs every cycle)
            nodes, sync = self.nodes, self.sync_count
            sws = tuple(n.statusword for n in nodes)
            fresh_l = [n.tpdo_seen_sync == sync for n in nodes]
            # a lost node's last statusword is stale: its state is unknown
            states = tuple(DriveState.UNKNOWN if n.lost else _state_of(sw)
                           for n, sw in zip(nodes, sws, strict=True))
            all_fresh = all(fresh_l)
            if self.state is MasterState.ENABLING and all_fresh \
                    and all(s is DriveState.OPERATION_ENABLED for s in states):
                self.state = MasterState.DRIVES_ENABLED
                self._targets = np.array([n.position for n in nodes], dtype=np.int64)
            elif self.state is MasterState.DISABLING and all_fresh and all(
                    s in (DriveState.SWITCH_ON_DISABLED, DriveState.FAULT) for s in states):
                self.state = MasterState.DRIVES_DISABLED
            elif self.state is MasterState.DRIVES_ENABLED:
                bad = [n for n, s, f in zip(nodes, states, fresh_l, strict=True)
                       if f and s is not DriveState.OPERATION_ENABLED]
                if bad:
                    n = bad[0]
                    self._enter_fault(t, n.id, f"node {n.id} ({n.joint}) left operation "
                                      f"enabled: {states[n.index].value} "
                                      f"(statusword 0x{n.statusword:04X})")
            counts = np.array([n.position for n in nodes], dtype=np.float64)
            return BusState(t, self.state, self.robot.counts_to_rad(counts), sws, states,
                            np.array(fresh_l), tuple(n.id for n in nodes if n.lost),
                            self.fault, np.array([n.tpdo_count for n in nodes]),
                            np.array([n.tpdo_seen_sync for n in nodes]), imu)

    def write(self, t: float, targets_rad: np.ndarray | None = None) -> None:
        """Send RPDO1 to every node, the master heartbeat when due, then SYNC.

        ``targets_rad`` (joint order) is used only when the master is active; ``None``
        holds the last targets. Targets past a joint limit are clamped and counted.

        Raises:
            TargetError: wrong length or a non-finite target (naming joint and value).
        """
        if targets_rad is not None:
            q = np.asarray(targets_rad, dtype=float)
            if q.shape != (len(self.nodes),):
                raise TargetError(f"targets_rad has shape {q.shape}: the robot has "
                                  f"{len(self.nodes)} joints")
            if not np.isfinite(q).all():
                k = int(np.flatnonzero(~np.isfinite(q))[0])
                raise TargetError(f"target of joint {self.nodes[k].joint} = {float(q[k])!r} rad: "
                                  "must be finite")
        with self._tx_lock:
            self._send_cycle(t, None if targets_rad is None else q)

    def _send_cycle(self, t: float, q: np.ndarray | None) -> None:
        """Pack and send one cycle (under ``_tx_lock``): RPDOs, heartbeat when due, SYNC."""
        msgs = self._rpdo_msgs
        with self._lock:
            state = self.state
            if state is MasterState.DRIVES_ENABLED and q is not None:
                over = np.abs(q) > self._limits_rad
                if over.any():
                    self.clamped += over
                    q = np.clip(q, -self._limits_rad, self._limits_rad)
                self._targets = self.robot.rad_to_counts(q)
            if state is MasterState.DRIVES_ENABLED:
                targets = self._targets.tolist()
                for n, msg in zip(self.nodes, msgs, strict=True):
                    n.cw = CW_ENABLE_OPERATION
                    _PDO.pack_into(msg.data, 0, CW_ENABLE_OPERATION, targets[n.index])
            else:
                for n, msg in zip(self.nodes, msgs, strict=True):
                    s = decode_state(n.statusword)
                    if state is MasterState.ENABLING:
                        cw = controlword_toward_enabled(s, n.cw)
                    elif state is MasterState.HALTED:
                        moving = s in (DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE)
                        cw = CW_QUICK_STOP if moving else CW_DISABLE_VOLTAGE
                    elif state is MasterState.DISABLING:
                        cw = controlword_toward_disabled(s)
                    else:
                        cw = CW_DISABLE_VOLTAGE
                    n.cw = cw
                    _PDO.pack_into(msg.data, 0, cw, n.position)
            self.sync_count += 1
            self._cycle_seen = 0
            if self._counter_n:
                self._counter = self._counter % self._counter_n + 1
                self._sync_msg.data[0] = self._counter
        bus = self.network.bus
        try:
            if bus is None:  # being reopened (recovery): the cycle is not sent
                raise can.CanOperationError("the CAN bus is closed (being reopened)")
            with self.network.send_lock:
                for msg in msgs:
                    bus.send(msg)
                if t >= self._next_master_hb:
                    hb = self.config.master_heartbeat_period_s
                    self._next_master_hb = max(self._next_master_hb + hb, t)
                    bus.send(self._master_hb_msg)
                self._sync_t = self._clock()
                bus.send(self._sync_msg)
            self.last_send_ok = True
        except (can.CanError, OSError) as exc:
            self.last_send_ok = False
            # A cycle that could not be sent (full transmit queue, bus gone) is counted and
            # reported, not raised: the daemon goes on, and the heartbeats on both sides
            # turn a bus that stays down into a named fault and a quick stop.
            with self._lock:
                self.counts["tx_errors"] += 1
                if self.counts["tx_errors"] == 1 or self.counts["tx_errors"] % 1000 == 0:
                    self.events.append(BusEvent(t, None, "tx_error",
                                                f"sending cycle {self.sync_count} failed "
                                                f"({self.counts['tx_errors']} so far): {exc}"))

    def _enter_fault(self, t: float, node_id: int | None, reason: str) -> None:
        if self.state is MasterState.HALTED:
            return
        self.state = MasterState.HALTED
        self.fault = reason
        self.events.append(BusEvent(t, node_id, "fault", reason))

    # ================================================================== frame handlers
    def _on_tpdo(self, can_id: int, data: bytes, timestamp: float) -> None:
        if len(data) != self._tpdo.size:
            self._bad(can_id)
            return
        now = self._clock()
        n = self._by_id[can_id - 0x180]
        sw, pos, *counter = self._tpdo.unpack(data)
        with self._lock:
            # with the SYNC counter, the SYNC a TPDO answers is the last one sent with that
            # counter (exact while a TPDO is less than n SYNCs late); without, the last sent
            answers = self.sync_count
            if counter:
                answers -= (self._counter - counter[0]) % self._counter_n
            if answers < n.tpdo_seen_sync:
                return  # older than what this node already answered: overtaken, dropped
            n.statusword, n.position = sw, pos
            n.tpdo_count += 1
            if n.tpdo_seen_sync != answers:
                n.tpdo_seen_sync = answers
                if answers != self.sync_count:
                    return
                self._cycle_seen += 1
                if self._cycle_seen == len(self.nodes):
                    self.latencies_s.append(now - self._sync_t)

    def _on_heartbeat(self, can_id: int, data: bytes, timestamp: float) -> None:
        if len(data) != 1:
            self._bad(can_id)
            return
        now = self._clock()
        n = self._by_id[can_id - 0x700]
        state = data[0] & 0x7F
        with self._lock:
            if state == 0 and self.state in _DRIVING:
                msg = f"node {n.id} ({n.joint}) rebooted (boot-up while {self.state.value})"
                self.events.append(BusEvent(now, n.id, "bootup", msg))
                self._enter_fault(now, n.id, msg)
            elif n.nmt == 0x05 and state != 0x05 and self.state in _DRIVING:
                self._enter_fault(now, n.id, f"node {n.id} ({n.joint}) left NMT operational "
                                  f"(heartbeat state 0x{state:02X})")
            n.nmt = state
            n.last_hb = now

    def _on_emcy(self, can_id: int, data: bytes, timestamp: float) -> None:
        if len(data) != _EMCY.size:
            self._bad(can_id)
            return
        code, register, extra = _EMCY.unpack(data)
        n = self._by_id[can_id - 0x080]
        with self._lock:
            n.emcy.append(EmcyError(code, register, extra, timestamp))
            self.counts["emcy"] += 1

    def _bad(self, can_id: int) -> None:
        with self._lock:
            self.bad_frames[can_id] += 1
            self.counts["bad_frames"] += 1

    def _count_unknown(self, msg: can.Message) -> None:
        """A frame whose id no configured node uses (or an error frame): counted."""
        with self._lock:
            self.unknown_ids[msg.arbitration_id] += 1

    def report(self) -> dict[str, object]:
        """Counters: SYNCs sent, TPDOs per node, bad frames and unknown ids, clamps."""
        with self._lock:
            return {
                "state": self.state.value,
                "fault": self.fault,
                "sync": self.sync_count,
                "tpdo": {n.id: n.tpdo_count for n in self.nodes},
                "bad_frames": {f"0x{k:03X}": v for k, v in sorted(self.bad_frames.items())},
                "unknown_ids": {f"0x{k:03X}": v for k, v in sorted(self.unknown_ids.items())},
                "clamped_targets": {n.joint: int(self.clamped[n.index]) for n in self.nodes},
                "emcy": self.counts["emcy"],
                "tx_errors": self.counts["tx_errors"],
                **({"imu": self.imu.report()} if self.imu is not None else {}),
            }
