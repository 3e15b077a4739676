"""The simulated IMU node on the CAN bus: CiA 301 NMT, heartbeat, SDO, two TPDOs at SYNC.

What stands where the robot's IMU board would (``config/imu.eds``): a ``canopen.LocalNode``
for the SDO server and the object dictionary, and on the bus

- NMT: boot-up at power-on and after reset node / reset communication, pre-operational,
  operational, stopped; TPDOs only in operational;
- heartbeat producer (0x1017), sent from :meth:`SimImuNode.tick` (so a killed node is
  silent);
- at each SYNC, in operational, once it has a reading: TPDO1 (0x180 + id) the turn rate and
  TPDO2 (0x280 + id) the acceleration, three i16 each in the BMI088's LSBs at the ranges
  0x2110 / 0x2111 (written by the master at bring-up; only the part's ranges are taken,
  anything else is refused with SDO abort 0609 0030h), saturating at full scale.

The reading is handed in by the simulated robot after each body step
(:meth:`SimImuNode.set_reading`, from the world's :class:`sim.imu.ImuSample`): a SYNC is
answered with the last reading given. This node is not a drive: it shares the drives'
``canopen.Network`` (one notifier per bus connection) and the NMT and SYNC frames, nothing
of their state machine.

Fault injection: :meth:`kill` (silent: no heartbeat, no PDO, no SDO answer) and
:meth:`revive` (boots again into pre-operational).
"""

from __future__ import annotations

import math
import os
import struct
import threading
from collections import Counter

import canopen
from canopen.sdo.exceptions import SdoAbortedError

from drivers.can_dispatch import send_frame
from drivers.eds import object_dictionary
from gaits.robot import ImuSpec
from sim.drive_node import (
    NMT_COMMAND_STATES,
    NMT_INITIALISING,
    NMT_OPERATIONAL,
    NMT_PRE_OPERATIONAL,
    NMT_STOPPED,
)
from sim.imu import G0_M_S2, ImuSample

_XYZ = struct.Struct("<hhh")
_ABORT_VALUE_RANGE = 0x06090030
#: the BMI088's ranges (data sheet: gyro register 0x0F, accelerometer register 0x41)
GYRO_RANGES_DEG_S = (125, 250, 500, 1000, 2000)
ACCEL_RANGES_G = (3, 6, 12, 24)
_DEG = math.pi / 180.0


def quantise(value: float, lsb: float) -> int:
    """``value`` in LSBs of size ``lsb``, rounded, saturating at the i16 limits."""
    return max(-32768, min(32767, round(value / lsb)))


class SimImuNode:
    """The IMU node of ``spec`` on ``network`` (see the module doc).

    Args:
        network: the canopen network of the simulated drives' bus (not yet connected is
            fine; :meth:`start` needs it connected).
        spec: node id and ranges from the robot description.
        eds_path: the IMU's EDS (``config/imu.eds``).
    """

    def __init__(self, network: canopen.Network, spec: ImuSpec,
                 eds_path: str | os.PathLike[str]) -> None:
        self.spec = spec
        self.node_id = spec.node_id
        self.network = network
        self.node = canopen.LocalNode(spec.node_id,
                                      object_dictionary(eds_path, spec.node_id, "imu.eds"))
        # the heartbeat comes from tick() (so a killed node is silent), not canopen's task
        self.node.nmt.start_heartbeat = self._set_heartbeat_ms  # type: ignore[method-assign,assignment]
        self._lock = threading.RLock()
        self.nmt = NMT_INITIALISING
        self.dead = False
        self.heartbeat_s = 0.0
        self.next_heartbeat_t = 0.0
        self.reading: ImuSample | None = None
        self.sync_count = 0
        self.counts: Counter[str] = Counter()
        self.node.add_write_callback(self._on_write)
        network.add_node(self.node)
        network.unsubscribe(0, self.node.nmt.on_command)
        network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
        network.subscribe(self.node.sdo.rx_cobid, self._on_sdo)
        network.subscribe(0x000, self._on_nmt)
        network.subscribe(0x080, self._on_sync)
        self._load_defaults()

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> SimImuNode:
        """Power on: the boot-up frame (the network must be connected)."""
        with self._lock:
            self._boot()
        return self

    def kill(self) -> None:
        """The node falls silent: no heartbeat, no PDO, no SDO answer."""
        with self._lock:
            self.dead = True

    def revive(self) -> None:
        """Power on again: boot-up, pre-operational, its settings back to the EDS's."""
        with self._lock:
            self.dead = False
            self._load_defaults()
            self._boot()

    def set_reading(self, sample: ImuSample) -> None:
        """The reading the next SYNC is answered with (the world's, sensor axes, SI)."""
        with self._lock:
            self.reading = sample

    def answering(self) -> bool:
        """True when this node answers every SYNC with its two TPDOs right away: alive,
        operational, with a reading (a lockstep harness waits for it then)."""
        with self._lock:
            return not self.dead and self.nmt == NMT_OPERATIONAL and self.reading is not None

    def tick(self, t: float) -> None:
        """The heartbeat, when due at ``t``."""
        with self._lock:
            if self.dead or self.nmt == NMT_INITIALISING:
                return
            if self.heartbeat_s > 0 and t >= self.next_heartbeat_t:
                self.next_heartbeat_t = max(self.next_heartbeat_t + self.heartbeat_s, t)
                send_frame(self.network, 0x700 + self.node_id, bytes([self.nmt]))

    # ------------------------------------------------------------------ what it sends
    def pdo_data(self) -> tuple[bytes, bytes]:
        """TPDO1 and TPDO2 of the current reading: rate and acceleration in LSBs."""
        r = self.reading
        assert r is not None
        g_lsb, a_lsb = self._lsb
        gyro = _XYZ.pack(*(quantise(float(v), g_lsb) for v in r.gyro_rad_s))
        accel = _XYZ.pack(*(quantise(float(v), a_lsb) for v in r.accel_m_s2))
        return gyro, accel

    # ------------------------------------------------------------------ object dictionary
    def _set_heartbeat_ms(self, ms: int) -> None:
        self.heartbeat_s = ms / 1000.0
        self.next_heartbeat_t = 0.0

    def _load_defaults(self) -> None:
        self.node.data_store.clear()
        self._set_heartbeat_ms(self._od_int(0x1017))
        self._set_lsb(self._gyro_range(), self._accel_range())

    def _set_lsb(self, gyro_deg_s: int, accel_g: int) -> None:
        """The size of one LSB of rate (rad/s) and of acceleration (m/s²) at these ranges
        (0x2110, 0x2111): what a TPDO's values are counted in."""
        self._lsb = (gyro_deg_s / 32768.0 * _DEG, accel_g / 32768.0 * G0_M_S2)

    def _od_int(self, index: int) -> int:
        var = self.node.object_dictionary[index]
        assert isinstance(var, canopen.objectdictionary.ODVariable)
        return int(var.decode_raw(self.node.get_data(index, 0)))

    def _gyro_range(self) -> int:
        return self._od_int(0x2110)

    def _accel_range(self) -> int:
        return self._od_int(0x2111)

    def _on_write(self, index: int, subindex: int, od: canopen.objectdictionary.ODVariable,
                  data: bytes) -> None:
        v = int(od.decode_raw(data))  # the written objects are integers
        if index == 0x2110 and v not in GYRO_RANGES_DEG_S:
            raise SdoAbortedError(_ABORT_VALUE_RANGE)
        if index == 0x2111 and v not in ACCEL_RANGES_G:
            raise SdoAbortedError(_ABORT_VALUE_RANGE)
        if index == 0x1017:
            self._set_heartbeat_ms(v)
        elif index == 0x2110:  # taken: stored once this returns
            self._set_lsb(v, self._accel_range())
        elif index == 0x2111:
            self._set_lsb(self._gyro_range(), v)

    # ------------------------------------------------------------------ frames
    def _boot(self) -> None:
        self.nmt = NMT_INITIALISING
        send_frame(self.network, 0x700 + self.node_id, b"\x00")
        self.nmt = NMT_PRE_OPERATIONAL

    def _on_sdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if self.dead or self.nmt == NMT_STOPPED:
            return
        if len(data) != 8:
            self.counts["bad_length"] += 1
            return
        with self._lock:
            self.node.sdo.on_request(can_id, data, timestamp)

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) != 2 or data[1] not in (0, self.node_id):
            return
        cmd = data[0]
        with self._lock:
            if self.dead:
                return
            if cmd in NMT_COMMAND_STATES:
                self.nmt = NMT_COMMAND_STATES[cmd]
            elif cmd in (0x81, 0x82):  # reset node, reset communication: defaults, boot-up
                self._load_defaults()
                self._boot()

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if len(data) > 1:
            return
        with self._lock:
            self.sync_count += 1
            if self.dead or self.nmt != NMT_OPERATIONAL or self.reading is None:
                return
            gyro, accel = self.pdo_data()
            send_frame(self.network, 0x180 + self.node_id, gyro)
            send_frame(self.network, 0x280 + self.node_id, accel)
            self.counts["tpdo"] += 2

