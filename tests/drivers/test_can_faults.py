"""Faults on the servo bus, in one process on python-can's virtual bus with a stepped clock:
boot-up timeout, a node that stops, a master that stops, following error, bad frames.

The master and the drives share a simulated clock that advances one control period per
cycle, so the heartbeat timings checked here are protocol times, not wall time.
"""

from __future__ import annotations

import itertools
import math
import struct
import time

import can
import numpy as np
import pytest

from drivers.canbus import CanBusConfig, open_bus
from drivers.cia402_config import MasterConfig
from drivers.cia402_master import Cia402Master
from drivers.cia402_master_state import MasterState
from drivers.errors import BootUpError, TargetError
from sim.drives import SimDriveSet
from tests.support import EDS, wait_until
from tests.support.can_rig import RigBase, SteppedClock

QUICK_STOP_ACTIVE = (0x6F, 0x07)  # x00x 0111
OPERATION_ENABLED = (0x6F, 0x27)  # x01x 0111
SWITCH_ON_DISABLED = (0x4F, 0x40)  # x1xx 0000
#: the master states enable() ends in
SETTLED = (MasterState.DRIVES_ENABLED, MasterState.HALTED)
_channels = itertools.count()


def is_state(sw: int, mask_value: tuple[int, int]) -> bool:
    return sw & mask_value[0] == mask_value[1]


class Rig(RigBase):
    """Master and simulated drives on one virtual channel, on a stepped clock."""

    def __init__(self, robot, node_ids=None, **master_kw) -> None:
        self.channel = f"faults{next(_channels)}"
        self.clock = SteppedClock()
        self.robot = robot
        self.silent: set[int] = set()
        self.drives = SimDriveSet(self.bus(), robot, EDS, clock=self.clock, node_ids=node_ids)
        self.drives.start()
        cfg = MasterConfig(**master_kw)
        self.master = Cia402Master(self.bus(), robot, EDS, cfg, clock=self.clock,
                                   sleep=self.sleep)

    def bus(self) -> can.BusABC:
        return open_bus(CanBusConfig("virtual", self.channel))

    def sleep(self, dt: float) -> None:
        """Advance simulated time; let the frames of this step cross the bus."""
        super().sleep(dt)
        m = self.master
        deadline = time.monotonic() + 0.05
        while time.monotonic() < deadline:
            waiting = [n for n in m.nodes if n.id not in self.silent and not n.lost
                       and n.tpdo_seen_sync != m.sync_count and n.nmt == 0x05]
            if not waiting:
                break
            time.sleep(0.0002)  # poll interval: until every answering node's TPDO is in
        # heartbeats and EMCYs of this step: no answer marks them received and neither side
        # counts the frames it sent or read, so the one wait left is a fixed half millisecond
        time.sleep(0.0005)


@pytest.fixture
def rig(robot):
    r = Rig(robot)
    yield r
    r.close()


def test_boot_timeout_names_the_missing_nodes(robot):
    r = Rig(robot, node_ids=range(1, 11), boot_timeout_s=0.2)
    try:
        with pytest.raises(BootUpError) as err:
            r.master.bring_up()
        assert err.value.missing == [11, 12]
        assert "11 (j11)" in str(err.value) and "12 (j12)" in str(err.value)
    finally:
        r.close()


def test_bring_up_reaches_operation_enabled_on_every_node(rig):
    st = rig.up()
    assert all(is_state(sw, OPERATION_ENABLED) for sw in st.statuswords)
    assert st.fresh.all() and st.lost == ()
    # configuration landed where CiA 402 puts it
    node = rig.master.nodes[4].remote
    assert node.sdo[0x6060].raw == 8
    assert (node.sdo[0x60C2][1].raw, node.sdo[0x60C2][2].raw) == (10, -3)
    assert node.sdo[0x1400][1].raw == 0x205 and node.sdo[0x1400][2].raw == 1
    assert node.sdo[0x1800][1].raw == 0x185 and node.sdo[0x1800][2].raw == 1
    assert node.sdo[0x1017].raw == 100
    assert node.sdo[0x1016][1].raw == (127 << 16) | 200
    assert node.sdo[0x607D][2].raw == 1024  # +90° at 4096 counts/rev


def test_positions_follow_targets_through_the_robot_description(rig):
    rig.up()
    q = np.linspace(-0.4, 0.4, 12)
    for k in range(80):  # ramp over 0.4 s (a step would trip the following-error limit)
        st = rig.cycle(q * min(1.0, k / 40))
    np.testing.assert_allclose(st.positions_rad, q, atol=2 * math.tau / 4096)
    np.testing.assert_allclose(rig.drives.positions_rad(), q, atol=2 * math.tau / 4096)
    expected_counts = np.rint(q * 4096 / math.tau)  # zero offsets 0, directions +1
    np.testing.assert_allclose(rig.drives.positions_counts(), expected_counts, atol=1)


def test_a_stopped_node_is_named_within_three_heartbeat_periods_others_quick_stop(rig):
    rig.up()
    period = rig.master.config.heartbeat_period_s
    for k in range(20):
        rig.cycle(np.full(12, 0.1 * math.sin(k / 10)))
    rig.drives.kill(5)
    rig.silent.add(5)
    t_kill = rig.clock.t
    for _ in range(100):
        st = rig.cycle()
        if st.master_state is MasterState.HALTED:
            break
    assert st.master_state is MasterState.HALTED
    assert st.lost == (5,)
    assert "node 5 (j05)" in st.fault and "heartbeat" in st.fault
    assert st.t - t_kill <= 3 * period
    for _ in range(30):
        st = rig.cycle()
    others = [sw for n, sw in zip(rig.master.nodes, st.statuswords, strict=True) if n.id != 5]
    assert all(is_state(sw, QUICK_STOP_ACTIVE) for sw in others)
    assert any(e.kind == "lost" and e.node_id == 5 for e in rig.master.events)
    still = rig.drives.positions_counts()
    rig.cycle()
    rig.cycle()
    np.testing.assert_array_equal(rig.drives.positions_counts(), still)  # stopped


def test_a_silent_master_makes_every_drive_quick_stop_and_say_so(rig):
    rig.up()
    for _ in range(10):
        rig.cycle(np.full(12, 0.05))
    consumer_timeout = rig.master.config.drive_consumer_timeout_s
    t_stop = rig.clock.t
    while rig.clock.t - t_stop < 2 * consumer_timeout:  # no write: no heartbeat, no SYNC
        rig.sleep(0.01)
    states = rig.drives.report()["nodes"]
    assert all(s["state"] == "quick_stop_active" for s in states.values())
    for n in range(1, 13):
        sw = rig.drives.drives[n].core.statusword
        assert is_state(sw, QUICK_STOP_ACTIVE), hex(sw)
    rig.master.read(rig.clock.t)
    heartbeat_emcys = [e for e in rig.master.events if e.kind == "emcy" and "0x8130" in e.message]
    assert sorted(e.node_id for e in heartbeat_emcys) == list(range(1, 13))


def test_following_error_emcy_is_decoded_and_fault_reset_recovers(rig):
    rig.up()
    q = np.zeros(12)
    q[2] = 1.2  # a step the servo cannot follow within the window and time-out
    for _ in range(30):
        st = rig.cycle(q)
        if st.master_state is MasterState.HALTED:
            break
    assert st.master_state is MasterState.HALTED
    emcy = [e for e in rig.master.events if e.kind == "emcy" and e.node_id == 3]
    assert emcy and "0x8611" in emcy[0].message and "following error" in emcy[0].message
    assert "node 3 (j03)" in st.fault
    for _ in range(10):
        st = rig.cycle()
    fault = (0x4F, 0x08)
    assert is_state(st.statuswords[2], fault)
    assert all(is_state(sw, QUICK_STOP_ACTIVE) for k, sw in enumerate(st.statuswords) if k != 2)
    assert rig.master.fault_reset()
    st = rig.master.run_until(lambda s: s.master_state in SETTLED, 1.0)
    assert st.master_state is MasterState.DRIVES_ENABLED
    assert all(is_state(sw, OPERATION_ENABLED) for sw in st.statuswords)
    for _ in range(40):
        st = rig.cycle(np.full(12, 0.2))  # within the servo's reach: no new fault
    assert st.master_state is MasterState.DRIVES_ENABLED
    np.testing.assert_allclose(st.positions_rad, 0.2, atol=2 * math.tau / 4096)


def test_a_stalled_joint_shows_on_the_bus_and_its_following_error_halts_the_master(rig):
    """A world whose joints lag their drives hands back what the encoders read
    (SimDriveSet.set_reached_rad): the master sees the stalled joint's reading, not the
    demand, and the drive's following error past 0x6065 for 0x6066 faults it (EMCY
    0x8611), which halts the master as any drive fault does."""
    rig.up()
    rig.drives.set_reached_rad(rig.drives.positions_rad())  # the joints where they start
    seen = []
    st = None
    for k in range(1, 80):  # ramp to 0.5 rad over 0.4 s: easy to follow, for a free joint
        q = np.full(12, min(0.5, 0.5 * k / 40))
        st = rig.cycle(q)
        reached = rig.drives.positions_rad()
        reached[2] = 0.0  # joint 3 stalled where it started
        rig.drives.set_reached_rad(reached)
        seen.append(st.positions_rad[2])
        if st.master_state is MasterState.HALTED:
            break
    assert st is not None and st.master_state is MasterState.HALTED
    assert max(abs(p) for p in seen) < 1e-9  # the bus showed the stalled joint all along
    assert "node 3 (j03)" in st.fault and "following error" in st.fault
    emcy = [e for e in rig.master.events if e.kind == "emcy" and "0x8611" in e.message]
    assert [e.node_id for e in emcy] == [3]
    # the error the drive reported: past the window (200 counts), by no more than the
    # ramp covers in the 0x6066 time-out (50 ms) and two cycles more
    fe = int(emcy[0].message.split("(following error ")[1].split()[0])
    per_cycle = 0.5 / 40 * 4096 / (2 * math.pi)  # counts
    assert 200 < fe <= 200 + 7 * per_cycle, fe


def test_bad_frames_reaching_the_master_are_counted_and_change_nothing(rig):
    rig.up()
    inj = rig.bus()
    try:
        for _ in range(5):
            rig.cycle(np.full(12, 0.1))
        for can_id, data in [(0x185, b"\x37\x02"), (0x706, b""), (0x087, b"\x11\x82\x00"),
                             (0x123, b"\x01\x02\x03"), (0x7E5, b"\x04" * 8)]:
            inj.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))
        for _ in range(40):
            st = rig.cycle(np.full(12, 0.1))
        rep = rig.master.report()
        assert rep["bad_frames"] == {"0x087": 1, "0x185": 1, "0x706": 1}
        assert rep["unknown_ids"] == {"0x123": 1, "0x7E5": 1}
        assert st.master_state is MasterState.DRIVES_ENABLED
        np.testing.assert_allclose(st.positions_rad, 0.1, atol=2 * math.tau / 4096)
        assert rig.drives.unknown_ids[0x123] == 1
    finally:
        inj.shutdown()


def test_master_refuses_non_finite_targets_and_clamps_past_limits(rig, robot):
    rig.up()
    q = np.zeros(12)
    q[2] = float("nan")
    with pytest.raises(TargetError, match=r"j03 = nan"):
        rig.master.write(rig.clock.t, q)
    with pytest.raises(TargetError, match=r"shape \(11,\)"):
        rig.master.write(rig.clock.t, np.zeros(11))
    limit = robot.joints[7].limits.position_rad
    over = 0
    for k in range(200):
        q = np.zeros(12)
        q[7] = min(3.0, 0.02 * k)  # 2 rad/s ramp, on to 3 rad: past +90°
        over += q[7] > limit
        st = rig.cycle(q)
        assert rig.drives.positions_rad()[7] <= limit + 1e-9
    assert st.master_state is MasterState.DRIVES_ENABLED
    assert rig.master.report()["clamped_targets"]["j08"] == over > 0
    assert st.positions_rad[7] == pytest.approx(limit, abs=2 * math.tau / 4096)


def test_dropped_heartbeats_alone_get_a_node_declared_lost(rig):
    rig.up()
    rig.drives.drop(2, ["heartbeat"])  # TPDOs keep coming: heartbeats are what counts
    t_drop = rig.clock.t
    for _ in range(60):
        st = rig.cycle()
        if st.master_state is MasterState.HALTED:
            break
    assert st.lost == (2,) and "node 2 (j02)" in st.fault
    assert st.t - t_drop <= 3 * rig.master.config.heartbeat_period_s
    assert rig.drives.report()["nodes"][2]["dropped_heartbeat"] >= 2


def test_delayed_tpdos_report_older_positions_and_are_not_a_fault(rig):
    rig.up()
    rig.drives.delay(3, 0.025)  # 2.5 control periods: answers land 3 SYNCs late
    rig.silent.add(3)  # the rig does not wait for node 3's late answers
    step = 0.005  # rad per cycle: a 0.5 rad/s ramp
    for k in range(40):
        st = rig.cycle(np.full(12, step * k))
    reported_lag = st.positions_rad[0] - st.positions_rad[2]
    actual = rig.drives.positions_rad()
    assert actual[2] == pytest.approx(actual[0], abs=2 * math.tau / 4096)  # it moved on time
    # a TPDO carries no SYNC number: the master sees node 3 three cycles in the past
    assert 2 * step <= reported_lag <= 4 * step + 2 * math.tau / 4096
    assert st.master_state is MasterState.DRIVES_ENABLED  # late is not lost: heartbeats still come
    rig.drives.delay(3, 0.0)


def test_an_injected_drive_fault_is_reported_with_its_emcy(rig):
    rig.up()
    rig.drives.raise_fault(9, 0x5530)
    for _ in range(10):
        st = rig.cycle()
    assert st.master_state is MasterState.HALTED and "node 9 (j09)" in st.fault
    emcy = [e for e in rig.master.events if e.kind == "emcy" and e.node_id == 9]
    assert emcy and "0x5530" in emcy[0].message
    assert st.drive_states[8].value == "fault"
    assert rig.master.fault_reset()
    st = rig.master.run_until(lambda s: s.master_state in SETTLED, 1.0)
    assert st.master_state is MasterState.DRIVES_ENABLED


def test_a_bus_that_refuses_to_send_is_counted_and_the_master_goes_on(rig, monkeypatch):
    rig.up()

    def full_queue(msg, timeout=None):
        raise can.CanOperationError("Transmit buffer full", error_code=105)  # ENOBUFS

    monkeypatch.setattr(rig.master.network.bus, "send", full_queue)
    rig.silent.update(range(1, 13))  # no SYNC goes out: do not wait for answers
    for _ in range(50):
        st = rig.cycle(np.full(12, 0.01))
    assert rig.master.report()["tx_errors"] == 50
    assert any(e.kind == "tx_error" for e in rig.master.events)
    # no SYNC, no heartbeat reach the drives: they quick-stop, the master sees them lost
    assert st.master_state is MasterState.HALTED
    assert all(s.name == "QUICK_STOP_ACTIVE" for s in rig.drives.states().values())


# --------------------------------------------------------------- drive side, raw frames
class RawMaster:
    """The master's side spoken in raw frames, to check the drive's bytes on the bus."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus

    def send(self, can_id: int, data: bytes) -> None:
        self.bus.send(can.Message(arbitration_id=can_id, data=data, is_extended_id=False))

    def expect(self, can_id: int, timeout: float = 1.0) -> can.Message:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            msg = self.bus.recv(0.05)
            if msg is not None and msg.arbitration_id == can_id:
                return msg
        raise AssertionError(f"no frame 0x{can_id:03X} within {timeout} s")

    def drain(self) -> None:
        while self.bus.recv(0.02) is not None:
            pass

    def sdo_write(self, node: int, index: int, sub: int, value: int, size: int) -> bytes:
        cmd = {1: 0x2F, 2: 0x2B, 4: 0x23}[size]
        payload = value.to_bytes(size, "little", signed=value < 0).ljust(4, b"\0")
        self.send(0x600 + node, bytes([cmd]) + struct.pack("<HB", index, sub) + payload)
        return bytes(self.expect(0x580 + node).data)

    def sync_tpdo(self, node: int) -> tuple[int, int]:
        self.send(0x080, b"")
        msg = self.expect(0x180 + node)
        assert len(msg.data) == 6
        return struct.unpack("<Hi", msg.data)


@pytest.fixture
def raw(robot):
    channel = f"raw{next(_channels)}"
    m = RawMaster(open_bus(CanBusConfig("virtual", channel)))
    drives = SimDriveSet(open_bus(CanBusConfig("virtual", channel)), robot, EDS, node_ids=[4])
    drives.start().run()
    boot = m.expect(0x704)
    assert bytes(boot.data) == b"\x00"  # boot-up frame
    yield drives, m
    m.bus.shutdown()
    drives.close()


def test_the_nodes_that_answered_a_sync_are_those_operational_when_it_came(raw):
    """A lockstep harness waits for the TPDOs of the nodes that answered the SYNC: a node
    started after it (the master's recovery runs on a thread of its own) is operational
    now, but sent nothing for that SYNC, and waiting for it would time out."""
    drives, m = raw
    m.send(0x080, b"")  # SYNC 1: node 4 pre-operational, no TPDO
    wait_until(lambda: drives.sync_count == 1, 2.0, "SYNC 1 read")
    m.send(0x000, b"\x01\x04")  # NMT start node 4, after the SYNC
    wait_until(lambda: drives.answering_nodes() == [4], 2.0, "node 4 operational")
    assert drives.answered_last_sync() == (1, [])
    m.drain()
    m.sync_tpdo(4)  # SYNC 2: answered
    assert drives.answered_last_sync() == (2, [4])
    drives.kill(4)
    m.send(0x080, b"")
    wait_until(lambda: drives.sync_count == 3, 2.0, "SYNC 3 read")
    assert drives.answered_last_sync() == (3, [])


def test_drive_protocol_bytes_and_bad_frames(raw):
    drives, m = raw
    assert m.sdo_write(4, 0x6060, 0, 8, 1)[0] == 0x60  # download response
    assert m.sdo_write(4, 0x6065, 0, 100_000, 4)[0] == 0x60  # no following-error trip here
    resp = m.sdo_write(4, 0x6060, 0, 3, 1)  # profile position: not implemented
    assert resp[0] == 0x80 and struct.unpack("<I", resp[4:8])[0] == 0x06090030
    # remapping a valid RPDO (COB-ID bit 31 clear): CiA 301 says disable it first
    resp = m.sdo_write(4, 0x1600, 1, 0x60FF0020, 4)
    assert resp[0] == 0x80 and struct.unpack("<I", resp[4:8])[0] == 0x06010000
    m.send(0x000, b"\x01\x04")  # NMT start node 4
    wait_until(lambda: drives.answering_nodes() == [4], 2.0, "node 4 operational")
    m.drain()
    sw, pos = m.sync_tpdo(4)
    assert sw & 0x4F == 0x40 and pos == 0  # switch on disabled, at zero
    for cw in (0x06, 0x07, 0x0F):
        m.send(0x204, struct.pack("<Hi", cw, 0))
        sw, _ = m.sync_tpdo(4)
    assert sw & 0x6F == 0x27  # operation enabled
    # wrong length RPDO: dropped, EMCY 0x8210 with error register bit 0
    m.drain()
    m.send(0x204, b"\x0f\x00\x00")
    emcy = m.expect(0x084)
    assert len(emcy.data) == 8 and struct.unpack_from("<H", emcy.data)[0] == 0x8210
    assert emcy.data[2] & 0x01
    # out-of-range target: clamped to +90°, statusword bit 11, never past the limit
    m.send(0x204, struct.pack("<Hi", 0x0F, 0x7FFFFFFF))
    for _ in range(80):
        sw, pos = m.sync_tpdo(4)
        assert pos <= 1024
    assert sw & (1 << 11)
    assert pos == 1024
    # SYNC of the wrong length, NMT of the wrong length, unknown id: counted, no answer
    m.drain()
    m.send(0x080, b"\x01\x02\x03\x04\x05")
    m.send(0x000, b"\x01")
    m.send(0x123, b"\xff")
    # the drives have read all three (the last one counted): a TPDO for the bad SYNC, the
    # first of them, would be on the bus by now
    wait_until(lambda: drives.report()["unknown_ids"], 2.0, "the unknown id counted")
    assert all(msg.arbitration_id != 0x184 for msg in iter(lambda: m.bus.recv(0.02), None))
    rep = drives.report()
    assert rep["counts"]["bad_length"] == 2
    assert rep["unknown_ids"] == {"0x123": 1}
    node = rep["nodes"][4]
    assert node["bad_rpdo_length"] == 1 and node["clamped_targets"] >= 1
    assert node["state"] == "operation_enabled"  # nothing crashed, still enabled
