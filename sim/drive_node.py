"""One simulated drive's object dictionary: a canopen ``LocalNode`` glued to a DriveCore.

The SDO server and the object dictionary come from canopen and the drive's EDS; this module
checks every SDO write against what the drive implements (CSP only, transmission type 1,
software limits inside the end stops) and refuses the rest with the CiA 301 abort code, and
answers reads of the live objects (statusword, position actual, mode display, error code,
error register) from the :class:`DriveCore`. A strict drive (the default of
:class:`sim.drives.SimDriveSet`) takes PDO mappings only by the CiA 301 procedure and
enables operation only when set up as CiA 402 and docs/design.md#the-servo-bus ask
(:mod:`sim.strict_drive`); a lenient one takes that PDO layout written in any order.
Either packs and unpacks its PDOs by the mapping it holds (:meth:`SimDrive.layout`), as
real drives do.
The bus side (NMT, SYNC, PDO, heartbeat, fault injection) is :mod:`sim.drives`.
"""

from __future__ import annotations

import struct
from collections import Counter
from dataclasses import dataclass, field

import canopen
from canopen.objectdictionary import ODVariable
from canopen.sdo.exceptions import SdoAbortedError

from drivers.eds import object_dictionary
from sim.cia402 import DriveCore, ServoParams
from sim.strict_drive import (
    ABORT_DEVICE_STATE,
    PDO_OBJECTS,
    Entry,
    check_pdo_write,
    decode_entry,
    enable_refusal,
    od_variable,
)

NMT_INITIALISING = 0x00
NMT_STOPPED = 0x04
NMT_OPERATIONAL = 0x05
NMT_PRE_OPERATIONAL = 0x7F
#: the NMT commands that move a node to a state of its own (a reset, 0x81 and 0x82, is a
#: boot-up and is each node's to handle): start, stop, enter pre-operational
NMT_COMMAND_STATES = {0x01: NMT_OPERATIONAL, 0x02: NMT_STOPPED, 0x80: NMT_PRE_OPERATIONAL}

EMCY_STRUCT = struct.Struct("<HB5s")
_RPDO1_MAP = (0x60400010, 0x607A0020)
_TPDO1_MAP = (0x60410010, 0x60640020)
_ABORT_VALUE_RANGE = 0x06090030
_ABORT_CANNOT_MAP = 0x06040041
_ABORT_MAP_LENGTH = 0x06040042
#: objects whose writes the strict rules check (sim.strict_drive)
_STRICT_OBJECTS = (0x1400, 0x1600, 0x1800, 0x1A00, 0x1016, 0x1019)
FRAME_KINDS = ("tpdo", "heartbeat", "emcy", "bootup")


@dataclass
class Injection:
    """What fault injection does to one drive's outgoing frames."""

    dead: bool = False
    drop: set[str] = field(default_factory=set)
    drop_probability: float = 1.0
    delay_s: float = 0.0


class SimDrive:
    """One simulated drive: a canopen LocalNode (SDO, object dictionary) and a DriveCore."""

    def __init__(self, node_id: int, name: str, eds_path: str, params: ServoParams, *,
                 strict: bool = True) -> None:
        self.node_id = node_id
        self.name = name
        self.strict = strict
        self.node = canopen.LocalNode(node_id, object_dictionary(eds_path, node_id))
        # canopen's NmtSlave would start a bus-side periodic heartbeat task on a write of
        # 0x1017; this drive produces its heartbeat from tick() so injected faults apply.
        self.node.nmt.start_heartbeat = self._set_heartbeat_ms  # type: ignore[method-assign]  # canopen's heartbeat replaced on purpose
        self.core = DriveCore(params)
        if strict:
            self.core.refuse_enable = lambda: enable_refusal(self)
        self._layouts: dict[int, tuple[Entry, ...]] = {}
        #: per mapping object: (index, subindex, bytes, struct) of each entry
        self._fields: dict[int, tuple[tuple[int, int, int, struct.Struct], ...]] = {}
        #: per mapping object: its entries packed as one struct (None: entry by entry)
        self._pdo_structs: dict[int, struct.Struct | None] = {}
        self._pdo_sizes: dict[int, int] = {}  # its bytes
        #: the positions of the controlword and the target among RPDO1's entries
        self._rpdo_at: tuple[int | None, int | None] = (None, None)
        self.sync_counter = 0  # counter byte of the last SYNC (0x1019 > 0), else 0
        self.sync_overflow = 0  # 0x1019
        self.sync_length_reported = False  # EMCY 0x8240 sent for the current SYNC length
        self.factory = params
        self.nmt = NMT_INITIALISING
        self.heartbeat_s = 0.0
        self.next_heartbeat_t = 0.0
        self.consumer_master_id = 0
        self.consumer_timeout_s = 0.0
        self.last_master_hb_t: float | None = None
        self.dt = 0.010
        self.rpdo_enabled = True
        self.tpdo_enabled = True
        #: (controlword, target position) of the last RPDO1, None for one its mapping lacks
        self.rpdo: tuple[int | None, int | None] | None = None
        self.last_motion_t: float | None = None
        #: the position demand before the last SYNC's step (counts) and that SYNC's time:
        #: the demand a CSP drive moves over its interpolation period
        #: (:meth:`sim.drives.SimDriveSet.interpolated_rad`)
        self.sync_from: float | None = None
        self.sync_t: float | None = None
        self.inj = Injection()
        self.counts: Counter[str] = Counter()
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        self.load_defaults(comm_only=False)

    # -------------------------------------------------------------- object dictionary
    def _set_heartbeat_ms(self, heartbeat_time_ms: int) -> None:
        # named as NmtSlave.start_heartbeat's parameter, which it replaces
        self.heartbeat_s = heartbeat_time_ms / 1000.0
        self.next_heartbeat_t = 0.0

    def load_defaults(self, comm_only: bool) -> None:
        """Object values as after power-on (reset node) or reset communication."""
        store = self.node.data_store
        for index in list(store):
            if not comm_only or 0x1000 <= index < 0x2000:
                del store[index]
        self.heartbeat_s = self.od_int(0x1017, 0) / 1000.0
        self.consumer_master_id = 0
        self.consumer_timeout_s = 0.0
        self.last_master_hb_t = None
        self.rpdo_enabled = self.tpdo_enabled = True
        self.rpdo = None
        self.sync_overflow = self.od_int(0x1019, 0) if 0x1019 in self.node.object_dictionary \
            else 0
        for mapping in PDO_OBJECTS:
            self._set_layout(mapping, self.od_int(mapping, 0))
        if not comm_only:
            p = self.factory
            self.core.params = ServoParams(**vars(p))
            self.core.mode = 0
            self.dt = 0.010
            # factory configuration: the joint's limits, as the robot description gives them
            for (index, sub), value in {
                (0x607D, 1): p.min_counts, (0x607D, 2): p.max_counts,
                (0x6080, 0): round(p.v_max), (0x6083, 0): round(p.a_max),
                (0x6085, 0): round(p.qs_decel),
            }.items():
                store.setdefault(index, {})[sub] = self.variable(index, sub).encode_raw(value)

    def _on_read(self, index: int, subindex: int, od: object) -> int | None:
        if self.strict:
            od_variable(self.node.object_dictionary, index, subindex)  # arrays: 1..sub 0 only
        c = self.core
        if index == 0x6041:
            return c.statusword
        if index == 0x6064:
            return round(c.actual)
        if index == 0x6061:
            return c.mode
        if index == 0x603F:
            return c.error_code
        if index == 0x1001:
            return c.error_register
        if index == 0x607A:
            return round(c.target)
        return None

    def _on_write(self, index: int, subindex: int, od: ODVariable,
                  data: bytes) -> None:
        """Check and apply an SDO write; raise SdoAbortedError to refuse it."""
        v = od.decode_raw(data)
        c, p = self.core, self.core.params
        if self.strict:
            od_variable(self.node.object_dictionary, index, subindex)  # arrays: 1..sub 0 only
        if not isinstance(v, int):
            return  # strings (0x1008..0x100A), stored as written: the objects below are integers
        if self.strict and index in _STRICT_OBJECTS:
            check_pdo_write(self, index, subindex, v)
        if index == 0x6040:
            if c.controlword(v, report=not self.strict) and self.strict:
                raise SdoAbortedError(ABORT_DEVICE_STATE)
        elif index == 0x607A:
            c.set_target(v)
        elif index == 0x6060:
            if v not in (0, 8):  # this drive implements cyclic synchronous position only
                raise SdoAbortedError(_ABORT_VALUE_RANGE)
            c.mode = v
        elif index == 0x605A:
            if v not in (2, 6):
                raise SdoAbortedError(_ABORT_VALUE_RANGE)
            p.quick_stop_option = v
        elif index == 0x6007:
            if v not in (0, 1, 2, 3):
                raise SdoAbortedError(_ABORT_VALUE_RANGE)
            p.abort_option = v
        elif index == 0x607D:
            lo = v if subindex == 1 else p.min_counts
            hi = v if subindex == 2 else p.max_counts
            f = self.factory
            if not f.min_counts <= lo < hi <= f.max_counts:  # never beyond the end stops
                raise SdoAbortedError(_ABORT_VALUE_RANGE)
            p.min_counts, p.max_counts = lo, hi
        elif index == 0x6065:
            p.fe_window = v
        elif index == 0x6066:
            p.fe_timeout_s = v / 1000.0
        elif index in (0x6080, 0x6083, 0x6085):
            if v <= 0:
                raise SdoAbortedError(_ABORT_VALUE_RANGE)
            attr = {0x6080: "v_max", 0x6083: "a_max", 0x6085: "qs_decel"}[index]
            setattr(p, attr, float(v))
        elif index == 0x60C2:
            value = self.od_int(0x60C2, 1) if subindex == 2 else v
            exp = self.od_int(0x60C2, 2) if subindex == 1 else v
            dt = value * 10.0 ** exp
            if subindex == 1 and not 0.0005 <= dt <= 0.1:
                raise SdoAbortedError(_ABORT_VALUE_RANGE)
            if 0.0005 <= dt <= 0.1:
                self.dt = dt
        elif index == 0x1017:
            self._set_heartbeat_ms(v)
        elif index == 0x1016 and subindex == 1:
            self.consumer_master_id = (v >> 16) & 0x7F
            self.consumer_timeout_s = (v & 0xFFFF) / 1000.0
            self.last_master_hb_t = None  # monitoring starts with the next heartbeat
        elif index == 0x1019:
            self.sync_overflow = v
            self.sync_counter = 0
        elif index in (0x1400, 0x1800) and subindex == 1:
            base = 0x200 if index == 0x1400 else 0x180
            if v & 0x7FF != base + self.node_id:
                raise SdoAbortedError(_ABORT_VALUE_RANGE)
            enabled = not v & 0x80000000
            if index == 0x1400:
                self.rpdo_enabled = enabled
                self.rpdo = None  # a PDO made anew starts without data
            else:
                self.tpdo_enabled = enabled
        elif index in (0x1400, 0x1800) and subindex == 2:
            if v != 1:  # synchronous, every SYNC: the only transmission type implemented
                raise SdoAbortedError(_ABORT_VALUE_RANGE)
        elif index in PDO_OBJECTS:
            if not self.strict:
                self._check_lenient_mapping(index, subindex, v)
            if subindex == 0:
                self._set_layout(index, v)

    def _check_lenient_mapping(self, index: int, subindex: int, v: int) -> None:
        """The lenient drive: the PDO layout of docs/design.md#the-servo-bus only, in any order."""
        mapping = _RPDO1_MAP if index == 0x1600 else _TPDO1_MAP
        if subindex == 0:
            if v not in (0, len(mapping)):
                raise SdoAbortedError(_ABORT_MAP_LENGTH)
            if v and tuple(self.od_int(index, k) for k in (1, 2)) != mapping:
                raise SdoAbortedError(_ABORT_CANNOT_MAP)
        elif subindex <= len(mapping):
            if v != mapping[subindex - 1]:
                raise SdoAbortedError(_ABORT_CANNOT_MAP)
        elif v != 0:
            raise SdoAbortedError(_ABORT_MAP_LENGTH)

    # -------------------------------------------------------------- PDO layout
    def _set_layout(self, mapping: int, count: int) -> None:
        entries = tuple(decode_entry(self.od_int(mapping, k)) for k in range(1, count + 1))
        self._layouts[mapping] = entries
        fields = []
        for index, sub, bits in entries:
            var = self.variable(index, sub)
            # mapped objects are numbers of their full length (checked when mapped)
            if var.data_type is None:
                raise KeyError(f"0x{index:04X}:{sub} has no data type to map")
            fields.append((index, sub, bits // 8, var.STRUCT_TYPES[var.data_type]))
        self._fields[mapping] = tuple(fields)
        # the whole PDO as one struct (little-endian, no padding: the entries end to end)
        # where each entry's struct is as long as its mapping says; else (24-, 40-, 48-,
        # 56-bit integers) entry by entry
        whole = struct.Struct("<" + "".join(st.format.lstrip("<") for _, _, _, st in fields))
        self._pdo_sizes[mapping] = sum(n for _, _, n, _ in fields)
        self._pdo_structs[mapping] = whole if whole.size == self._pdo_sizes[mapping] else None
        if mapping == 0x1600:  # where the controlword and the target sit (the last of each)
            at = {index: k for k, (index, _, _, _) in enumerate(fields)}
            self._rpdo_at = (at.get(0x6040), at.get(0x607A))

    def layout(self, mapping: int) -> tuple[Entry, ...]:
        """The entries (index, subindex, bits) PDO mapping object ``mapping`` holds now."""
        return self._layouts[mapping]

    def rpdo_size(self) -> int:
        """Bytes an RPDO1 must have by the current mapping."""
        return self._pdo_sizes[0x1600]

    def unpack_rpdo(self, data: bytes | bytearray) -> tuple[int | None, int | None]:
        """(controlword, target position) from an RPDO1 of :meth:`rpdo_size` bytes by the
        current mapping (None for an object it does not carry)."""
        whole = self._pdo_structs[0x1600]
        values: list[int] | tuple[int, ...]
        if whole is not None:
            values = whole.unpack(data)
        else:
            values, k = [], 0
            for _, _, n, st in self._fields[0x1600]:
                values.append(st.unpack_from(data, k)[0])
                k += n
        cw_at, target_at = self._rpdo_at
        return (None if cw_at is None else values[cw_at],
                None if target_at is None else values[target_at])

    def pack_tpdo(self) -> bytes:
        """TPDO1 by the current mapping: live values from the servo, the SYNC counter of the
        SYNC it answers (0x2001), anything else from the object dictionary."""
        c = self.core
        values = []
        for index, sub, _, _ in self._fields[0x1A00]:
            if index == 0x6041:
                values.append(c.statusword)
            elif index == 0x6064:
                values.append(round(c.actual))
            elif index == 0x2001:
                values.append(self.sync_counter)
            else:
                values.append(self.od_int(index, sub))
        whole = self._pdo_structs[0x1A00]
        if whole is not None:
            return whole.pack(*values)
        return b"".join(st.pack(v) for (_, _, _, st), v in zip(self._fields[0x1A00], values,
                                                               strict=True))

    def variable(self, index: int, subindex: int) -> ODVariable:
        """The dictionary's variable at ``index:subindex`` (KeyError if it has none)."""
        obj = self.node.object_dictionary[index]
        if not isinstance(obj, ODVariable):
            return obj[subindex]
        if subindex:
            raise KeyError(f"0x{index:04X} is a variable: it has no sub-index {subindex}")
        return obj

    def od_int(self, index: int, subindex: int) -> int:
        """The integer object ``index:subindex`` holds now."""
        value = self.variable(index, subindex).decode_raw(self.node.get_data(index, subindex))
        if not isinstance(value, int):
            raise TypeError(f"0x{index:04X}:{subindex} is not an integer: {value!r}")
        return value
