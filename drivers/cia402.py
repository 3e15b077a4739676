"""CiA 402 drive profile, master side: decode the statusword, choose the controlword.

The bit patterns are those of CiA 402 (IEC 61800-7-201), section "state machine":

=========================  ==========================  =====
state                      statusword                  mask
=========================  ==========================  =====
not ready to switch on     xxxx xxxx x0xx 0000         0x4F
switch on disabled         xxxx xxxx x1xx 0000         0x4F
ready to switch on         xxxx xxxx x01x 0001         0x6F
switched on                xxxx xxxx x01x 0011         0x6F
operation enabled          xxxx xxxx x01x 0111         0x6F
quick stop active          xxxx xxxx x00x 0111         0x6F
fault reaction active      xxxx xxxx x0xx 1111         0x4F
fault                      xxxx xxxx x0xx 1000         0x4F
=========================  ==========================  =====

Controlword commands (bits 7, 3, 2, 1, 0): shutdown 0xxx x110, switch on 0xxx 0111,
enable operation 0xxx 1111, disable voltage 0xxx xx0x, quick stop 0xxx x01x,
disable operation 0xxx 0111, fault reset 0→1 edge on bit 7.
"""

from __future__ import annotations

from enum import Enum


class DriveState(Enum):
    """The eight states of the CiA 402 power drive state machine."""

    NOT_READY_TO_SWITCH_ON = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"
    UNKNOWN = "unknown"


#: (mask, value, state), tried in order
_DECODE: tuple[tuple[int, int, DriveState], ...] = (
    (0x4F, 0x00, DriveState.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, DriveState.SWITCH_ON_DISABLED),
    (0x6F, 0x21, DriveState.READY_TO_SWITCH_ON),
    (0x6F, 0x23, DriveState.SWITCHED_ON),
    (0x6F, 0x27, DriveState.OPERATION_ENABLED),
    (0x6F, 0x07, DriveState.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, DriveState.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, DriveState.FAULT),
)

# Statusword bits beyond the state
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11
SW_FOLLOWING_ERROR = 1 << 13

# Controlword commands
CW_SHUTDOWN = 0x0006
CW_SWITCH_ON = 0x0007
CW_ENABLE_OPERATION = 0x000F
CW_DISABLE_VOLTAGE = 0x0000
CW_QUICK_STOP = 0x0002
CW_DISABLE_OPERATION = 0x0007
CW_FAULT_RESET = 0x0080

#: modes of operation (0x6060)
MODE_CSP = 8


def decode_state(statusword: int) -> DriveState:
    """The CiA 402 state a statusword reports (UNKNOWN for a pattern the standard lacks)."""
    for mask, value, state in _DECODE:
        if statusword & mask == value:
            return state
    return DriveState.UNKNOWN


def controlword_toward_enabled(state: DriveState, previous_cw: int) -> int:
    """The controlword that moves a drive in ``state`` one step toward operation enabled.

    A fault is reset by a rising edge of bit 7: if the previous controlword already had
    bit 7 set, send 0 first so the next cycle makes the edge.
    """
    if state is DriveState.FAULT:
        return CW_DISABLE_VOLTAGE if previous_cw & CW_FAULT_RESET else CW_FAULT_RESET
    if state in (DriveState.SWITCH_ON_DISABLED, DriveState.NOT_READY_TO_SWITCH_ON):
        return CW_SHUTDOWN
    if state is DriveState.READY_TO_SWITCH_ON:
        return CW_SWITCH_ON
    if state in (DriveState.SWITCHED_ON, DriveState.OPERATION_ENABLED):
        return CW_ENABLE_OPERATION
    if state is DriveState.QUICK_STOP_ACTIVE:
        return CW_DISABLE_VOLTAGE  # leave quick stop through switch on disabled
    return CW_DISABLE_VOLTAGE  # fault reaction active, unknown: wait


def controlword_toward_disabled(state: DriveState) -> int:
    """Orderly shutdown: operation enabled → switched on → ready → switch on disabled."""
    if state is DriveState.OPERATION_ENABLED:
        return CW_DISABLE_OPERATION
    if state is DriveState.SWITCHED_ON:
        return CW_SHUTDOWN
    return CW_DISABLE_VOLTAGE
