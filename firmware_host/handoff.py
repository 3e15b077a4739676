"""Hand-offs from the daemon's non-real-time threads to its control cycle.

Zenoh callbacks (pose, command, plan) never touch the controller: they put what arrived
into one of these, and the cycle drains them at its top (as ros2_control's
``realtime_tools::RealtimeBuffer``: a non-real-time writer, a real-time reader that never
blocks). No lock is shared between a callback and the cycle: each box is a
``collections.deque``, whose ``append`` and ``popleft`` are atomic in CPython, so neither
side can hold the other up.

- :class:`LatestBox` — one slot, the newest value wins (poses: only the latest matters).
- :class:`Mailbox` — a bounded queue that refuses when full (commands, decoded plans:
  nothing is dropped silently; the sender hears "busy").
- :class:`Request` — a command waiting for the cycle's answer, which the cycle gives on
  its own thread and the sender is told of (``on_answer``); a sender that gives up first
  *withdraws* the request and the cycle skips it, so nothing is done that the sender was
  told was not.
"""

from __future__ import annotations

import threading
from collections import deque
from collections.abc import Callable
from typing import Generic, TypeVar

T = TypeVar("T")
R = TypeVar("R")


class LatestBox(Generic[T]):
    """A single slot: :meth:`put` replaces, :meth:`take` empties (newest value, or None)."""

    __slots__ = ("_slot", "puts")

    def __init__(self) -> None:
        self._slot: deque[T] = deque(maxlen=1)
        self.puts = 0

    def put(self, value: T) -> None:
        self._slot.append(value)  # maxlen=1: the older value, if any, is dropped
        self.puts += 1

    def take(self) -> T | None:
        try:
            return self._slot.popleft()
        except IndexError:
            return None


class Mailbox(Generic[T]):
    """A bounded FIFO: :meth:`put` returns False (and keeps nothing) when ``capacity``
    items wait; :meth:`drain` takes everything waiting, oldest first."""

    __slots__ = ("_items", "capacity", "refused")

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"capacity = {capacity!r}: must be >= 1")
        self.capacity = capacity
        self._items: deque[T] = deque()
        self.refused = 0

    def put(self, item: T) -> bool:
        # two senders may both see room for the last place: the bound is then exceeded by
        # at most the number of sending threads (one per zenoh queryable), never more
        if len(self._items) >= self.capacity:
            self.refused += 1
            return False
        self._items.append(item)
        return True

    def drain(self) -> list[T]:
        out: list[T] = []
        pop = self._items.popleft
        try:
            while True:
                out.append(pop())
        except IndexError:
            return out

    def __len__(self) -> int:
        return len(self._items)


class Request(Generic[T, R]):
    """A ``body`` for the cycle and, once it has been handled, its ``reply``.

    The cycle calls :meth:`claim` before acting: False means the sender has withdrawn it
    (:meth:`withdraw`, timed out) and it must be skipped. A claimed request may be answered
    later (a start is answered when the drives are enabled): :meth:`answer` calls
    ``on_answer``.
    """

    __slots__ = ("_lock", "_state", "arrived_s", "body", "on_answer", "reply")

    def __init__(self, body: T, arrived_s: float) -> None:
        self.body = body
        self.arrived_s = arrived_s
        self.reply: R | None = None
        self._lock = threading.Lock()  # held for two assignments, by one side or the other
        self._state = "new"  # new → claimed → answered, or new → withdrawn
        self.on_answer: Callable[[], None] | None = None  # told when it is answered

    def claim(self) -> bool:
        with self._lock:
            if self._state != "new":
                return False
            self._state = "claimed"
            return True

    def answer(self, reply: R) -> None:
        with self._lock:
            if self._state == "answered":
                return
            self.reply = reply
            self._state = "answered"
        if self.on_answer is not None:
            self.on_answer()

    def withdraw(self) -> bool:
        """Give up on a request the cycle has not claimed: True if it is withdrawn (it will
        never be acted on), False if the cycle has it already (its answer will come)."""
        with self._lock:
            if self._state == "new":
                self._state = "withdrawn"
            return self._state == "withdrawn"

    @property
    def withdrawn(self) -> bool:
        return self._state == "withdrawn"

    @property
    def claimed(self) -> bool:
        return self._state in ("claimed", "answered")
