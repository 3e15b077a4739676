"""One simulated CiA 402 servo drive, without the bus: state machine and servo model.

:class:`DriveCore` is a pure step the bus glue (:mod:`sim.drives`) drives: it is handed
controlwords, targets and the interpolation period; it never reads a clock. Positions are
encoder counts (float inside, rounded on the bus), velocities counts/s, accelerations
counts/s².

The servo model follows a cyclic synchronous position (CSP) target with velocity
feed-forward (the rate of consecutive targets) plus a first-order lag ``tau_s``, bounded
by the velocity limit, the acceleration limit and the braking distance ``v²/2a``; targets
are clamped to the software position limits (0x607D) and the clamp shows in statusword
bit 11 (internal limit active). A following error above 0x6065 for longer than 0x6066
faults the drive (EMCY 0x8611).

Where the joint is a servo of its own that may lag or stall (the rigid-body world's
geared servo, :mod:`sim.geared_servo`), :attr:`DriveCore.position` is the drive's
*demand*, what the joint is asked to reach, and the world hands back what the joint's
encoder read (:attr:`DriveCore.measured`): the position actual value (0x6064,
:attr:`DriveCore.actual`) on the bus and the following error are then the joint's, as on
a real drive; without it the joint is where the demand is.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum

# EMCY codes (CiA 301 / CiA 402)
EMCY_NO_ERROR = 0x0000
EMCY_GENERIC = 0x1000
EMCY_HEARTBEAT = 0x8130
EMCY_PDO_LENGTH = 0x8210
EMCY_FOLLOWING_ERROR = 0x8611
EMCY_PARAMETER = 0x6320

# error register (0x1001) bits
ERR_GENERIC = 0x01
ERR_COMMUNICATION = 0x10
ERR_PROFILE = 0x20


class DriveState(Enum):
    """Drive-side states with the statusword bits (0..6) each one shows."""

    NOT_READY = 0x0000
    SWITCH_ON_DISABLED = 0x0040
    READY_TO_SWITCH_ON = 0x0031  # ready, voltage enabled, quick stop off (bit 5 = 1)
    SWITCHED_ON = 0x0033
    OPERATION_ENABLED = 0x0037
    QUICK_STOP_ACTIVE = 0x0017  # bit 5 = 0: quick stop active
    FAULT_REACTION_ACTIVE = 0x001F
    FAULT = 0x0008


_MOVING = (DriveState.OPERATION_ENABLED, DriveState.QUICK_STOP_ACTIVE,
           DriveState.FAULT_REACTION_ACTIVE)


@dataclass
class ServoParams:
    """Servo model and drive parameters, in counts and seconds."""

    v_max: float  # counts/s (0x6080)
    a_max: float  # counts/s² (0x6083)
    qs_decel: float  # counts/s² (0x6085)
    tau_s: float  # lag of the position loop
    min_counts: int  # 0x607D:1
    max_counts: int  # 0x607D:2
    fe_window: int = 200  # counts (0x6065)
    fe_timeout_s: float = 0.050  # (0x6066)
    quick_stop_option: int = 6  # 0x605A: 2 = then switch on disabled, 5/6 = stay
    abort_option: int = 3  # 0x6007: 0 none, 1 fault, 2 disable voltage, 3 quick stop


@dataclass
class DriveCore:
    """State machine of CiA 402 and a CSP servo; emits EMCYs into :attr:`emcy_out`."""

    params: ServoParams
    position: float = 0.0
    velocity: float = 0.0
    state: DriveState = DriveState.NOT_READY
    mode: int = 0  # 0x6060
    error_code: int = 0  # 0x603F
    error_register: int = 0  # 0x1001
    target: float = 0.0
    emcy_out: list[tuple[int, int, bytes]] = field(default_factory=list)
    clamped_targets: int = 0  # counted by the bus glue, once per received frame
    #: what the joint's encoder reads (counts) where the joint lags its demand; None: the
    #: joint is at :attr:`position`
    measured: float | None = None
    _last_cw: int = 0
    _fe_time: float = 0.0
    _limit_active: bool = False
    _fe_flag: bool = False
    _prev_target: float | None = None  # last cycle's target: velocity feed-forward
    #: a strict drive's check before operation enabled: the reason it refuses, or None
    refuse_enable: Callable[[], str | None] | None = None
    refusal: str | None = None  # the reason of the last refused enable

    @property
    def actual(self) -> float:
        """Position actual value (0x6064), counts: the encoder's reading, or the demand
        where the joint follows it exactly."""
        return self.position if self.measured is None else self.measured

    def power_on(self) -> None:
        """Transition 1: not ready to switch on → switch on disabled, after self-test."""
        if self.state is DriveState.NOT_READY:
            self.state = DriveState.SWITCH_ON_DISABLED

    # ------------------------------------------------------------ state machine
    @property
    def statusword(self) -> int:
        sw = self.state.value | (1 << 9)  # remote: controlled over the bus
        if self._limit_active:
            sw |= 1 << 11
        if self._fe_flag:
            sw |= 1 << 13
        if (self.state is DriveState.OPERATION_ENABLED
                and abs(self.target - self.actual) <= 2.0 and self.velocity == 0.0):
            sw |= 1 << 10
        return sw

    def controlword(self, cw: int, *, report: bool = True) -> str | None:
        """Apply a controlword (0x6040), as CiA 402's transition table says.

        Returns why operation enabled was refused (:attr:`refuse_enable`), or None; a
        refusal stops at switched on and, with ``report``, sends EMCY 0x6320 once per
        new controlword."""
        cw &= 0xFFFF
        if cw == self._last_cw and cw & 0x8F == 0x0F and self.state is DriveState.OPERATION_ENABLED:
            return None  # enable operation held while enabled, as every cycle: no transition
        rising_reset = bool(cw & 0x80) and not self._last_cw & 0x80
        repeated = cw == self._last_cw
        self._last_cw = cw
        s = self.state
        if s is DriveState.FAULT:
            if rising_reset:
                self.state = DriveState.SWITCH_ON_DISABLED  # transition 15
                self.error_code = 0
                self.error_register = 0
                self._fe_flag = False
                self._fe_time = 0.0
                self.emcy_out.append((EMCY_NO_ERROR, 0, b""))
            return None
        if s in (DriveState.NOT_READY, DriveState.FAULT_REACTION_ACTIVE) or cw & 0x80:
            return None
        if not cw & 0x02:
            cmd = "disable_voltage"
        elif not cw & 0x04:
            cmd = "quick_stop"
        elif not cw & 0x01:
            cmd = "shutdown"
        elif not cw & 0x08:
            cmd = "switch_on"  # also 'disable operation'
        else:
            cmd = "enable"
        new = _TRANSITIONS.get((s, cmd), s)
        if s is DriveState.QUICK_STOP_ACTIVE and new is DriveState.OPERATION_ENABLED \
                and self.params.quick_stop_option not in (5, 6, 7, 8):
            new = s  # transition 16 only where the quick stop option code allows it
        refusal = None
        if new is DriveState.OPERATION_ENABLED and s is not DriveState.OPERATION_ENABLED \
                and self.refuse_enable is not None:
            refusal = self.refuse_enable()
            if refusal is not None:
                new = DriveState.SWITCHED_ON if s is not DriveState.QUICK_STOP_ACTIVE else s
                self.refusal = refusal
                if report and not repeated:
                    self.emcy_out.append((EMCY_PARAMETER, ERR_GENERIC,
                                          b"\x00" * 5))
        if new is DriveState.OPERATION_ENABLED and s is not DriveState.OPERATION_ENABLED:
            self.position = self.actual  # the demand starts where the joint is
            self.target = self.position  # no jump on enable
            self._prev_target = None
            self._fe_time = 0.0
        if new is not DriveState.QUICK_STOP_ACTIVE and new not in _MOVING:
            self.velocity = 0.0
        self.state = new
        return refusal

    def quick_stop(self) -> None:
        """Quick stop from inside the drive (e.g. the master's heartbeat stopped)."""
        if self.state is DriveState.OPERATION_ENABLED:
            self.state = DriveState.QUICK_STOP_ACTIVE
        elif self.state in (DriveState.READY_TO_SWITCH_ON, DriveState.SWITCHED_ON):
            self.state = DriveState.SWITCH_ON_DISABLED

    def raise_fault(self, code: int, register: int = ERR_GENERIC, data: bytes = b"") -> None:
        """Enter fault reaction active (transition 13) and emit an EMCY with ``code``."""
        if self.state in (DriveState.FAULT, DriveState.FAULT_REACTION_ACTIVE):
            return
        self.error_code = code
        self.error_register = register
        self.state = (DriveState.FAULT_REACTION_ACTIVE if self.state in _MOVING
                      else DriveState.FAULT)
        self.emcy_out.append((code, register, data))

    def communication_lost(self) -> None:
        """Apply the abort connection option code (0x6007) after a heartbeat timeout."""
        self.emcy_out.append((EMCY_HEARTBEAT, ERR_GENERIC | ERR_COMMUNICATION, b""))
        opt = self.params.abort_option
        if opt == 1:
            self.raise_fault(EMCY_HEARTBEAT, ERR_GENERIC | ERR_COMMUNICATION)
            self.emcy_out.pop()  # one EMCY for one event
        elif opt == 2:
            self.state = DriveState.SWITCH_ON_DISABLED
            self.velocity = 0.0
        elif opt == 3:
            self.quick_stop()

    # ------------------------------------------------------------ motion
    def set_target(self, target_counts: int) -> None:
        """Latch a CSP target, clamped to the software position limits (0x607D)."""
        p = self.params
        t = min(max(target_counts, p.min_counts), p.max_counts)
        self._limit_active = t != target_counts
        if self.state is DriveState.OPERATION_ENABLED and self.mode == 8:
            self.target = float(t)

    def step(self, dt: float) -> None:
        """Advance the servo by one interpolation period ``dt`` (s)."""
        p = self.params
        s = self.state
        if s is DriveState.OPERATION_ENABLED and self.mode == 8:
            e = self.target - self.position
            # CSP: the target's own rate (from consecutive targets) is fed forward, the
            # position loop corrects the rest, as a real drive's interpolator does
            v_ff = 0.0 if self._prev_target is None else (self.target - self._prev_target) / dt
            self._prev_target = self.target
            v_fb = math.copysign(min(abs(e) / p.tau_s, math.sqrt(2.0 * p.a_max * abs(e))), e)
            v_des = min(max(v_ff + v_fb, -p.v_max), p.v_max)
            self._accelerate(v_des, p.a_max, dt, e)
            if abs(self.target - self.actual) > p.fe_window:
                self._fe_time += dt
                if self._fe_time > p.fe_timeout_s + 1e-12:
                    self._fe_flag = True
                    self.raise_fault(EMCY_FOLLOWING_ERROR, ERR_GENERIC | ERR_PROFILE,
                                     int(self.target - self.actual).to_bytes(
                                         4, "little", signed=True))
            else:
                self._fe_time = 0.0
        elif s in (DriveState.QUICK_STOP_ACTIVE, DriveState.FAULT_REACTION_ACTIVE):
            self.brake(dt)
            if self.velocity == 0.0:
                if s is DriveState.FAULT_REACTION_ACTIVE:
                    self.state = DriveState.FAULT  # transition 14
                elif p.quick_stop_option in (1, 2, 3, 4):
                    self.state = DriveState.SWITCH_ON_DISABLED  # transition 12
        else:
            self.velocity = 0.0

    def brake(self, dt: float) -> None:
        """Decelerate at the quick stop deceleration toward standstill."""
        self._accelerate(0.0, self.params.qs_decel, dt, None)

    def _accelerate(self, v_des: float, a: float, dt: float, e: float | None) -> None:
        dv = max(-a * dt, min(a * dt, v_des - self.velocity))
        self.velocity += dv
        step = self.velocity * dt
        if e is not None and abs(step) > abs(e):  # do not pass the target in one step
            step = e
            self.velocity = e / dt if dt > 0 else 0.0
            if abs(e) < 1e-9:
                self.velocity = 0.0
        pos = self.position + step
        p = self.params
        if pos <= p.min_counts or pos >= p.max_counts:  # end stop: never past the limit
            pos = min(max(pos, p.min_counts), p.max_counts)
            self.velocity = 0.0
        self.position = pos


_S = DriveState
_TRANSITIONS: dict[tuple[DriveState, str], DriveState] = {
    (_S.SWITCH_ON_DISABLED, "shutdown"): _S.READY_TO_SWITCH_ON,  # 2
    (_S.READY_TO_SWITCH_ON, "switch_on"): _S.SWITCHED_ON,  # 3
    (_S.READY_TO_SWITCH_ON, "enable"): _S.OPERATION_ENABLED,  # 3 + 4
    (_S.READY_TO_SWITCH_ON, "disable_voltage"): _S.SWITCH_ON_DISABLED,  # 7
    (_S.READY_TO_SWITCH_ON, "quick_stop"): _S.SWITCH_ON_DISABLED,  # 7
    (_S.SWITCHED_ON, "enable"): _S.OPERATION_ENABLED,  # 4
    (_S.SWITCHED_ON, "shutdown"): _S.READY_TO_SWITCH_ON,  # 6
    (_S.SWITCHED_ON, "disable_voltage"): _S.SWITCH_ON_DISABLED,  # 10
    (_S.SWITCHED_ON, "quick_stop"): _S.SWITCH_ON_DISABLED,  # 10
    (_S.OPERATION_ENABLED, "switch_on"): _S.SWITCHED_ON,  # 5
    (_S.OPERATION_ENABLED, "shutdown"): _S.READY_TO_SWITCH_ON,  # 8
    (_S.OPERATION_ENABLED, "disable_voltage"): _S.SWITCH_ON_DISABLED,  # 9
    (_S.OPERATION_ENABLED, "quick_stop"): _S.QUICK_STOP_ACTIVE,  # 11
    (_S.QUICK_STOP_ACTIVE, "disable_voltage"): _S.SWITCH_ON_DISABLED,  # 12
    (_S.QUICK_STOP_ACTIVE, "enable"): _S.OPERATION_ENABLED,  # 16
}
