"""A synchronous in-process CAN bus: python-can interface ``lockstep``.

Every :class:`LockstepBus` opened on the same channel in one process is a node on one bus.
:meth:`~LockstepBus.send` puts the frame on the channel and, before it returns, hands it
to every other connection on that channel — no queue between threads, no reader thread,
no copy of the frame but one per receiver. That is what a simulation in lockstep wants:
when the master's SYNC has been sent, the simulated drives have already handled it and
their TPDOs have already reached the master.

How a frame reaches a connection:

- a connection read by a :class:`can.Notifier` (canopen's ``Network.connect`` attaches one)
  gets the frame from its notifier's listeners, called on the sending thread (the notifier's
  own reader thread then only ever waits);
- any other connection gets it in its receive queue, for :meth:`~can.BusABC.recv`.

Frames are delivered in the order they were put on the bus, to every connection in that
order, as on a real bus: a frame sent by a listener while another is being delivered (a
drive's TPDO in answer to SYNC) waits until the current frame has reached every
connection, and is delivered before the outer :meth:`~LockstepBus.send` returns. Receive
filters (:meth:`~can.BusABC.set_filters`) apply to both paths; ``receive_own_messages``
reflects a connection's frames back to it, as with python-can's ``virtual`` interface.

Threads: each thread delivers the frames it sends (and those its listeners send in turn);
it never waits for another thread's delivery and never delivers another thread's frames.
A sender may hold locks of its own while it sends (canopen's ``Network.send_lock``, for
one), so either would risk a deadlock. One thread — a lockstep simulation — sees one bus
order; with several sending at once, each thread's frames keep their order, but two
threads' frames may reach two connections interleaved differently, and a connection's
listeners may run on two threads at once (canopen's, the master's and the simulated drives'
take their own locks).

Limits: a listener must not wait for the answer to a frame it sends (the answer is
delivered only after the listener returns), nor send on a connection whose own send is
being delivered on its thread (canopen's send lock would be taken twice; canopen's masters
and the simulated drives never do). A listener that raises is reported to its notifier's
listeners' ``on_error`` (and stored in ``Notifier.exception``); if none handles it, that
notifier gets no more frames, as python-can's reader thread stops on an unhandled error.
The sender never sees a receiver's error, as on a real bus.

Errors: :class:`can.CanOperationError` for a send or receive on a closed connection.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from typing import Any

import can
from can import Message

from drivers.inprocess_bus import Channel, InProcessBus, copy_frame

log = logging.getLogger(__name__)
_now = time.time


class _Channel(Channel["LockstepBus"]):
    """The connections on one channel, and per thread the frames waiting for delivery."""

    def __init__(self) -> None:
        super().__init__()
        self._local = threading.local()
        # the connections, and each sender's receivers among them (by the sender's id): a
        # new pair when the connections change, so an answer is never another set's
        self._receivers: tuple[tuple[LockstepBus, ...], dict[int, tuple[LockstepBus, ...]]] = (
            (), {})

    def receivers(self, sender: LockstepBus) -> tuple[LockstepBus, ...]:
        """The connections a frame of ``sender`` reaches, in the channel's order."""
        buses = self.buses
        cached_for, cache = self._receivers
        if cached_for is not buses:
            cache = {}
            self._receivers = (buses, cache)
        r = cache.get(id(sender))
        if r is None:
            r = cache[id(sender)] = tuple(
                b for b in buses if b is not sender or b.receive_own_messages)
        return r

    def delivery(self) -> _Delivery:
        """This thread's delivery state on the channel."""
        d: _Delivery | None = getattr(self._local, "d", None)
        if d is None:
            d = self._local.d = _Delivery()
        return d


class _Delivery:
    """What one thread is delivering: whether it is, and the frames its listeners sent."""

    __slots__ = ("active", "pending")

    def __init__(self) -> None:
        self.active = False
        self.pending: deque[tuple[LockstepBus, Message]] = deque()


class LockstepBus(InProcessBus):
    """One connection to a synchronous in-process channel (see the module doc; the
    arguments are :class:`drivers.inprocess_bus.InProcessBus`'s)."""

    KIND = "Lockstep"
    _channel: _Channel

    def __init__(self, channel: Any = "lockstep", receive_own_messages: bool = False,
                 preserve_timestamps: bool = False, **kwargs: Any) -> None:
        self._broken: set[int] = set()  # ids of notifiers stopped by an unhandled error
        self._notifiers: tuple[can.Notifier, ...] = ()  # the running notifier reading it
        super().__init__(channel, receive_own_messages, preserve_timestamps, **kwargs)

    @classmethod
    def _new_channel(cls) -> _Channel:
        return _Channel()

    # ------------------------------------------------------------------ python-can API
    def send(self, msg: Message, timeout: float | None = None) -> None:
        """Put ``msg`` on the bus; every other connection has it when this returns (when
        called by a listener during a delivery: once that delivery is done).

        Raises:
            can.CanOperationError: this connection is closed.
        """
        if not self._open:
            self._check_open()
        stamp = msg.timestamp if self.preserve_timestamps else _now()
        channel = self._channel
        d = getattr(channel._local, "d", None) or channel.delivery()
        if d.active:  # a listener sends: after the frame being delivered, in order
            # a copy: the caller may reuse msg once send returns, before it is delivered
            d.pending.append((self, copy_frame(msg, stamp, self.channel_id)))
            return
        d.active = True
        sender, frame, private = self, msg, False  # msg itself: delivered before return
        try:
            while True:
                receivers = channel.receivers(sender)
                last = len(receivers) - 1
                for k, bus in enumerate(receivers):
                    # each receiver its own frame; a queued copy can go to the last one
                    bus._deliver(frame, stamp, bus is sender,
                                 frame if private and k == last else None)
                if not d.pending:
                    return
                sender, frame = d.pending.popleft()
                stamp, private = frame.timestamp, True
        finally:
            d.active = False
            d.pending.clear()  # only left over when a delivery raised

    # ------------------------------------------------------------------ delivery
    def _deliver(self, frame: Message, stamp: float, echo: bool,
                 mine: Message | None = None) -> None:
        """Hand ``frame`` to this connection: ``mine`` if given (a copy no one else holds),
        else a new copy of it."""
        if not self._open or (self._filters is not None and not self._matches_filters(frame)):
            return
        msg = mine if mine is not None else copy_frame(frame, stamp, self.channel_id)
        msg.is_rx = not echo
        notifiers = self._notifiers
        for n in notifiers:
            if n.stopped:
                notifiers = ()
        if not notifiers:
            # python-can lets a connection have one running notifier at a time: the one
            # found stays this connection's until it stops
            notifiers = self._notifiers = tuple(
                n for n in can.Notifier.find_instances(self) if not n.stopped)
            if not notifiers:
                self._queue.put(msg)
                return
        for n in notifiers:
            if id(n) in self._broken:
                continue
            try:
                for listener in n.listeners:  # as the notifier's own thread iterates them
                    listener(msg)
            except Exception as exc:  # what the notifier's reader thread would do
                n.exception = exc
                if not _on_error(n, exc):
                    log.error("a listener on %s failed; its notifier gets no more frames: %r",
                              self.channel_info, exc)
                    self._broken.add(id(n))


def _on_error(notifier: can.Notifier, exc: Exception) -> bool:
    """Call ``on_error`` of the notifier's listeners; whether one handled it."""
    handled = False
    for listener in notifier.listeners:
        on_error = getattr(listener, "on_error", None)
        if on_error is None:
            continue
        try:
            on_error(exc)
        except NotImplementedError:
            continue
        handled = True
    return handled
