"""The daemon's lifecycle: its states, the transitions between them and what each allows.

=============  ===============================================  ==============================
state          what it means                                    what it allows
=============  ===============================================  ==============================
unconfigured   started, nothing opened                          configure, shutdown
inactive       bus up, drives read, pose read; drives not       plan upload, activate,
               enabled, motion refused                          shutdown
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
answers the command with it and carries on.
"""

from __future__ import annotations

from enum import Enum

from gaits.errors import SnakectlError


class State(Enum):
    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FAULT = "fault"
    ESTOP = "estop"
    FINALIZED = "finalized"


class TransitionError(SnakectlError):
    """An action the current state does not allow."""


#: (state, action) → next state
TRANSITIONS: dict[tuple[State, str], State] = {
    (State.UNCONFIGURED, "configure"): State.INACTIVE,
    (State.INACTIVE, "activate"): State.ACTIVE,
    (State.ACTIVE, "deactivate"): State.INACTIVE,
    (State.FAULT, "reset"): State.INACTIVE,
    (State.ESTOP, "reset"): State.INACTIVE,
    **{(s, "fault"): State.FAULT for s in State if s not in (State.FINALIZED, State.ESTOP)},
    **{(s, "estop"): State.ESTOP for s in State if s is not State.FINALIZED},
    **{(s, "shutdown"): State.FINALIZED for s in State if s is not State.FINALIZED},
}

#: what a state allows besides its transitions
ALLOWS: dict[State, frozenset[str]] = {
    State.UNCONFIGURED: frozenset(),
    State.INACTIVE: frozenset({"upload"}),
    State.ACTIVE: frozenset({"upload", "gait", "pause", "resume", "stop", "motion"}),
    State.FAULT: frozenset(),
    State.ESTOP: frozenset(),
    State.FINALIZED: frozenset(),
}


class Lifecycle:
    """The current state and its history of transitions (time, from, action, to, reason)."""

    def __init__(self) -> None:
        self.state = State.UNCONFIGURED
        self.history: list[tuple[float, State, str, State, str]] = []
        self.reason = ""

    def can(self, action: str) -> bool:
        return (self.state, action) in TRANSITIONS or action in ALLOWS[self.state]

    def require(self, action: str) -> None:
        """Raise unless the current state allows ``action``."""
        if not self.can(action):
            raise TransitionError(f"{action!r} is not allowed in state {self.state.value!r}")

    def apply(self, action: str, t_s: float, reason: str = "") -> State:
        """Take the transition ``action``. A fault in fault or e-stop, and an e-stop in
        e-stop, change nothing (an e-stop on top of a fault does)."""
        if (action == "fault" and self.state in (State.FAULT, State.ESTOP)) or (
                action == "estop" and self.state is State.ESTOP):
            return self.state
        nxt = TRANSITIONS.get((self.state, action))
        if nxt is None:
            raise TransitionError(f"{action!r} is not allowed in state {self.state.value!r}")
        self.history.append((t_s, self.state, action, nxt, reason))
        self.state = nxt
        self.reason = reason
        return nxt
