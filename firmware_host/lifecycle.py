"""The daemon's lifecycle: its states, the transitions between them and what each allows.

=============  ===============================================  ==============================
state          what it means                                    what it allows
=============  ===============================================  ==============================
unconfigured   started, nothing opened                          configure, shutdown
inactive       bus up, drives read, pose read; drives not       plan upload, activate,
               enabled, motion refused                          shutdown
enabling       ``start`` taken: the drives are being walked     plan upload, deactivate,
               to operation enabled; motion refused until       shutdown (→ active when every
               every drive reports it                           drive is enabled)
active         drives enabled, the cycle sends targets; the     plan upload, gait commands,
               gait runs, or holds (paused, no plan, no pose)   pause/resume/stop, deactivate
fault          a drive faulted or was lost, or the bus failed:  reset (→ inactive), shutdown
               the others quick-stopped; motion refused
estop          e-stop commanded: every drive quick-stopped      reset (→ inactive), shutdown
               within one cycle; motion refused
finalized      shut down: bus closed, log finalised             nothing
=============  ===============================================  ==============================

Fault and e-stop can be entered from any state but finalized. Transitions that a state does
not allow raise :class:`TransitionError`, which names the state and the action; the daemon
answers the command with it and carries on. ``active`` is entered only by ``enabled``, which
the controller takes when every drive reports operation enabled: a state never says more
than the bus does.
"""

from __future__ import annotations

from collections import deque
from enum import Enum

from gaits.errors import SnakectlError


class LifecycleState(Enum):
    """The daemon's lifecycle states (their values are the ``state`` of the status)."""

    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ENABLING = "enabling"
    ACTIVE = "active"
    FAULT = "fault"
    ESTOP = "estop"
    FINALIZED = "finalized"


_S = LifecycleState  # the short name inside this module


class TransitionError(SnakectlError):
    """An action the current state does not allow."""


#: (state, action) → next state
TRANSITIONS: dict[tuple[_S, str], _S] = {
    (_S.UNCONFIGURED, "configure"): _S.INACTIVE,
    (_S.INACTIVE, "activate"): _S.ENABLING,
    (_S.ENABLING, "enabled"): _S.ACTIVE,
    (_S.ENABLING, "deactivate"): _S.INACTIVE,
    (_S.ACTIVE, "deactivate"): _S.INACTIVE,
    (_S.FAULT, "reset"): _S.INACTIVE,
    (_S.ESTOP, "reset"): _S.INACTIVE,
    **{(s, "fault"): _S.FAULT for s in _S if s not in (_S.FINALIZED, _S.ESTOP)},
    **{(s, "estop"): _S.ESTOP for s in _S if s is not _S.FINALIZED},
    **{(s, "shutdown"): _S.FINALIZED for s in _S if s is not _S.FINALIZED},
}

#: what a state allows besides its transitions
ALLOWS: dict[_S, frozenset[str]] = {
    _S.UNCONFIGURED: frozenset(),
    _S.INACTIVE: frozenset({"upload"}),
    _S.ENABLING: frozenset({"upload"}),
    _S.ACTIVE: frozenset({"upload", "gait", "pause", "resume", "stop", "motion"}),
    _S.FAULT: frozenset(),
    _S.ESTOP: frozenset(),
    _S.FINALIZED: frozenset(),
}


class Lifecycle:
    """The current state and its history of transitions (time, from, action, to, reason)."""

    def __init__(self) -> None:
        self.state = _S.UNCONFIGURED
        self.history: deque[tuple[float, _S, str, _S, str]] = deque(maxlen=1000)
        self.reason = ""

    def can(self, action: str) -> bool:
        return (self.state, action) in TRANSITIONS or action in ALLOWS[self.state]

    def require(self, action: str) -> None:
        """Raise unless the current state allows ``action``."""
        if not self.can(action):
            raise TransitionError(f"{action!r} is not allowed in state {self.state.value!r}")

    def apply(self, action: str, t_s: float, reason: str = "") -> _S:
        """Take the transition ``action``. A fault in fault or e-stop, and an e-stop in
        e-stop, change nothing (an e-stop on top of a fault does)."""
        if (action == "fault" and self.state in (_S.FAULT, _S.ESTOP)) or (
                action == "estop" and self.state is _S.ESTOP):
            return self.state
        nxt = TRANSITIONS.get((self.state, action))
        if nxt is None:
            raise TransitionError(f"{action!r} is not allowed in state {self.state.value!r}")
        self.history.append((t_s, self.state, action, nxt, reason))
        self.state = nxt
        self.reason = reason
        return nxt
