"""A canopen network's received frames handed to its subscribers by CAN id, in one call, and
its frames sent without python-can's checks: the per-frame path of the CiA 402 master and
of the simulated drives.

canopen reads a bus through a ``can.Notifier`` whose first listener (its
``MessageListener``) feeds every frame to ``Network.notify``, which calls the callbacks
subscribed to the frame's id and then its ``NodeScanner``; the master and the drives each
add a listener of their own that counts the frames with ids none of their nodes uses.
:class:`ByIdDispatch` is those listeners in one: it takes canopen's place in
``Network.listeners`` (before ``connect``) and, for each frame, calls the callbacks of
``Network.subscribers`` for its id — the same dictionary, so ``subscribe`` and
``unsubscribe`` work as before, also after connecting — and hands the frames with ids
outside the owner's set to the owner's count. As canopen's listener does, it drops error and remote
frames and logs a callback's exception instead of passing it on (one callback that fails
never stops the bus being read). What it leaves out is canopen's ``NodeScanner``: these
networks never scan (:mod:`drivers.scan` uses a network of its own, with canopen's
listener).

:func:`send_frame` is ``Network.send_message`` for an 11-bit data frame with the frame built
field by field (python-can's ``Message(...)`` with its argument checks costs three times
as much): under the network's send lock, the notifier's stored error raised after it, as
canopen does.

Errors: what the bus's ``send`` raises (``can.CanError``); ``RuntimeError`` when the
network is not connected.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Container

import can
import canopen

log = logging.getLogger(__name__)

_new_message = can.Message.__new__


class ByIdDispatch(can.Listener):
    """The listener of ``network`` (module doc): each data frame to the callbacks
    subscribed to its id (error and remote frames to none); every frame that is an error
    frame, has an extended id or an id not in ``known`` (a set the owner may add to later)
    to ``unknown`` too, for counting."""

    def __init__(self, network: canopen.Network, known: Container[int],
                 unknown: Callable[[can.Message], None]) -> None:
        self.subscribers = network.subscribers
        self.known = known
        self.unknown = unknown

    def on_message_received(self, msg: can.Message) -> None:
        can_id = msg.arbitration_id
        if msg.is_error_frame or msg.is_extended_id or can_id not in self.known:
            self.unknown(msg)
        if msg.is_error_frame or msg.is_remote_frame:
            return
        callbacks = self.subscribers.get(can_id)
        if callbacks:
            data, stamp = msg.data, msg.timestamp
            for callback in callbacks:
                try:
                    callback(can_id, data, stamp)
                except Exception as exc:  # as canopen's MessageListener: the bus goes on
                    log.error("CAN id 0x%03X: %r", can_id, exc)

    # python-can's Notifier and the lockstep bus call a listener: one call, not two
    __call__ = on_message_received

    def stop(self) -> None:
        """Nothing to release."""


def install(network: canopen.Network, known: Container[int],
            unknown: Callable[[can.Message], None]) -> ByIdDispatch:
    """Put a :class:`ByIdDispatch` in place of canopen's listeners of ``network`` (before
    it connects); returns it."""
    dispatch = ByIdDispatch(network, known, unknown)
    # canopen's Network.listeners is typed by its first item, its own MessageListener; the
    # notifier takes any can.Listener
    network.listeners[:] = [dispatch]  # type: ignore[list-item]  # any Listener
    return dispatch


def send_frame(network: canopen.Network, can_id: int, data: bytes | bytearray) -> None:
    """Send an 11-bit data frame ``can_id`` with ``data`` on ``network`` (module doc).

    Raises:
        RuntimeError: the network is not connected.
        can.CanError: the bus could not send it.
    """
    bus = network.bus
    if not bus:
        raise RuntimeError("Not connected to CAN bus")
    m = _new_message(can.Message)
    m.timestamp = 0.0
    m.arbitration_id = can_id
    m.is_extended_id = False
    m.is_remote_frame = False
    m.is_error_frame = False
    m.channel = None
    m.dlc = len(data)
    m.data = bytearray(data)
    m.is_fd = False
    m.is_rx = True
    m.bitrate_switch = False
    m.error_state_indicator = False
    with network.send_lock:
        bus.send(m)
    notifier = network.notifier
    if notifier is not None and notifier.exception is not None:
        network.check()
