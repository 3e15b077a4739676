"""The robot's Zenoh bus: typed publish/subscribe, queryables and requests, liveliness.

Joining the bus — :class:`~drivers.zenoh_config.ZenohConfig`,
:func:`~drivers.zenoh_config.keys` (``snake/<robot>/...``),
:func:`~drivers.zenoh_config.open_session` and the errors — is :mod:`drivers.zenoh_config`.
Everything in this module is handed an open session.

Threads: zenoh runs every callback given here on a Python thread of its own, one thread per
subscriber or queryable (zenoh's ``indirect`` callbacks), so the callbacks of one subscriber
never overlap each other but do run beside the caller's threads. Keep them short (hand the
message to the control loop, e.g. through a lock-protected slot or a queue). A subscriber
declared ``direct`` runs its callback on the thread that delivers the sample instead: for a
sample put on the same session, the publisher's own thread, before its ``put`` returns (a
simulator in lockstep with the daemon); for a sample from the network, a zenoh network
thread, which the callback then holds up — not for a robot.

Shutdown: ``close()`` of a subscriber or service, and ``session.close()``, return at once;
a callback already running finishes on its thread, samples and queries still queued are
dropped. Close the subscribers and services first, then the session; a publisher or
:func:`request` used after that raises :class:`ZenohError`.

Errors (all :class:`~gaits.errors.SnakectlError`, defined in :mod:`drivers.zenoh_config`):
``ZenohError`` for a session that cannot open or is closed, ``ZenohTimeoutError`` when no
reply came in time, ``ZenohRemoteError`` when the remote handler failed; a bad
``ZenohConfig`` raises :class:`~gaits.errors.ConfigError`.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Generic, TypeVar, cast

import zenoh

from drivers.messages import Message, MessageError, decode, encode
from drivers.zenoh_config import (
    ZenohError,
    ZenohRemoteError,
    ZenohTimeoutError,
    describe_session,
    keys,
    short_error,
)
from gaits.errors import ConfigError, SnakectlError

if TYPE_CHECKING:
    from gaits.robot import Robot

__all__ = [
    "DeferredService",
    "MessagePublisher",
    "MessageSubscriber",
    "PendingQuery",
    "Service",
    "alive_robots",
    "declare_alive",
    "declare_publisher",
    "is_alive",
    "publish",
    "request",
    "serve",
    "serve_deferred",
    "subscribe",
]

log = logging.getLogger(__name__)

#: the zenoh encoding of every message payload
JSON = zenoh.Encoding.APPLICATION_JSON

M = TypeVar("M", bound=Message)


# ---------------------------------------------------------------------------------------------
# publish / subscribe


class MessagePublisher(Generic[M]):
    """A declared publisher of one message type on one key (cheaper than :func:`publish`
    on the 100 Hz path: the key is resolved once)."""

    def __init__(self, session: zenoh.Session, key: str, type_: type[M],
                 robot: Robot | None = None) -> None:
        self.key = key
        self.type = type_
        self.robot = robot
        self._pub = session.declare_publisher(key, encoding=JSON)
        self.sent = 0
        # whether a subscriber is known, kept by zenoh's calls on each change (asking
        # ``matching_status`` each cycle crossed into zenoh and its locks every time)
        self._matching = False
        self._matching_listener = self._pub.declare_matching_listener(self._on_matching)
        # zenoh's stub types matching_status as bool; at run time it is a MatchingStatus
        self._matching = cast("zenoh.MatchingStatus", self._pub.matching_status).matching

    def put(self, msg: M) -> None:
        """Check (against the publisher's robot, when it has one), encode and publish ``msg``.

        Raises:
            MessageError: ``msg`` breaks a rule of its type (nothing is sent).
            TypeError: ``msg`` is not of this publisher's type.
            ZenohError: the session is closed.
        """
        if not isinstance(msg, self.type):
            raise TypeError(f"{self.key} carries {self.type.__name__}, "
                            f"not {type(msg).__name__}")
        data = encode(msg, self.robot)
        try:
            self._pub.put(data)
        except zenoh.ZError as exc:
            raise ZenohError(f"put on {self.key} failed: {short_error(str(exc))}") from None
        self.sent += 1

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self._matching = status.matching

    @property
    def matched(self) -> bool:
        """Whether a subscriber to this key is known to the session right now."""
        return self._matching

    def wait_matched(self, timeout_s: float) -> bool:
        """Wait (polling) until a subscriber is known, up to ``timeout_s``; returns whether one
        is. A subscriber declared in another session takes a few ms to become known, and
        samples put before that are not delivered to it."""
        deadline = time.monotonic() + timeout_s
        while not self.matched:
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.002)
        return True

    def close(self) -> None:
        self._matching_listener.undeclare()
        self._pub.undeclare()


def declare_publisher(session: zenoh.Session, key: str, type_: type[M],
                      robot: Robot | None = None) -> MessagePublisher[M]:
    """A :class:`MessagePublisher` of ``type_`` on ``key``; with ``robot``, each message is
    checked against it too (:func:`drivers.messages.encode`)."""
    return MessagePublisher(session, key, type_, robot)


def publish(session: zenoh.Session, key: str, msg: Message) -> None:
    """Check, encode and publish one message (declares nothing).

    Raises:
        MessageError: ``msg`` breaks a rule of its type (nothing is sent).
        ZenohError: the session is closed.
    """
    data = encode(msg)
    try:
        session.put(key, data, encoding=JSON)
    except zenoh.ZError as exc:
        raise ZenohError(f"put on {key} failed: {short_error(str(exc))}") from None


class MessageSubscriber(Generic[M]):
    """A subscriber that decodes every sample as ``type_`` and hands it to a callback.

    A malformed sample never reaches the callback and never raises: it is counted in
    :attr:`malformed` (the last error kept in :attr:`last_error`). An exception raised by the
    callback is logged and counted in :attr:`callback_errors`; the subscriber keeps going.
    ``direct``: the callback runs on the delivering thread (see the module doc), where this
    zenoh can do that; :attr:`direct` says whether it does.
    """

    def __init__(self, session: zenoh.Session, key: str, type_: type[M],
                 callback: Callable[[M], object], direct: bool = False) -> None:
        self.key = key
        self.type = type_
        self.received = 0
        self.malformed = 0
        self.callback_errors = 0
        self.last_error: MessageError | None = None
        self._callback = callback
        self._closed = False
        handler: Any = self._on_sample
        self.direct = False
        if direct:
            try:  # zenoh's own word for it: not indirect (marked unstable by zenoh)
                handler = zenoh.handlers.Callback(self._on_sample, indirect=False)
                self.direct = True
            except (AttributeError, TypeError):  # a zenoh without the choice: a thread
                log.warning("this zenoh cannot run callbacks directly; %s uses a thread", key)
        self._sub = session.declare_subscriber(key, handler)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if self._closed:  # zenoh still hands over samples queued before the undeclare
            return
        try:
            msg = decode(sample.payload.to_bytes(), self.type)
        except MessageError as exc:
            self.malformed += 1
            self.last_error = exc
            return
        self.received += 1
        try:
            self._callback(msg)
        except Exception:
            self.callback_errors += 1
            log.exception("callback of the subscriber on %s failed", self.key)

    def close(self) -> None:
        """Undeclare. Returns at once: a callback already running finishes on its thread,
        samples still queued for it are dropped, none starts afterwards."""
        self._closed = True
        self._sub.undeclare()


def subscribe(session: zenoh.Session, key: str, type_: type[M],
              callback: Callable[[M], object], *, direct: bool = False
              ) -> MessageSubscriber[M]:
    """Subscribe to ``key``; ``callback(msg)`` runs on the subscriber's zenoh thread (or, if
    ``direct``, on the delivering thread) for each valid ``type_`` message. See
    :class:`MessageSubscriber` for malformed samples."""
    return MessageSubscriber(session, key, type_, callback, direct)


# ---------------------------------------------------------------------------------------------
# queryables and requests


def serve(session: zenoh.Session, key: str, handler: Callable[[bytes], bytes]) -> Service:
    """Declare a queryable on ``key`` answered by ``handler`` (see :class:`Service`). The
    handler runs on the queryable's zenoh thread, one query at a time."""
    return Service(session, key, handler)


def request(session: zenoh.Session, key: str, payload: bytes, timeout_s: float) -> bytes:
    """Send ``payload`` in a get on ``key`` and return the first reply's bytes.

    A get that no queryable matches comes back empty at once; that happens while the
    queryable's declaration is still on its way (a session just opened), so the get is sent
    again every 50 ms until ``timeout_s``. A query that reached a queryable is never resent.

    Raises:
        ZenohTimeoutError: no reply within ``timeout_s``; names the key, the session's
            endpoints and how many peers or routers it is connected to.
        ZenohRemoteError: the queryable's handler failed (its error text).
        ZenohError: the session is closed.
        ConfigError: ``timeout_s`` is not > 0.
    """
    if not timeout_s > 0:
        raise ConfigError("timeout_s", timeout_s, "must be > 0")
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            break
        try:
            replies = list(session.get(key, payload=payload, encoding=JSON, timeout=left))
        except zenoh.ZError as exc:
            raise ZenohError(f"get on {key} failed: {short_error(str(exc))}") from None
        for reply in replies:
            if reply.ok is not None:
                return reply.ok.payload.to_bytes()
            err = reply.err
            assert err is not None
            text = err.payload.to_bytes().decode("utf-8", "replace")
            if text == "Timeout":  # zenoh's own (a handler error reads "Type: text")
                raise ZenohTimeoutError(key, timeout_s, describe_session(session))
            raise ZenohRemoteError(key, text)
        time.sleep(min(0.05, max(0.0, deadline - time.monotonic())))
    raise ZenohTimeoutError(key, timeout_s, describe_session(session) + "; no queryable answered")


def declare_alive(session: zenoh.Session, robot: str) -> zenoh.LivelinessToken:
    """The daemon's liveliness token on ``snake/<robot>/alive``; it vanishes from the bus
    when the token is undeclared or the session closes (or the process dies)."""
    return session.liveliness().declare_token(keys(robot).alive)


def is_alive(session: zenoh.Session, robot: str, timeout_s: float = 1.0) -> bool:
    """Whether a live token of ``robot``'s daemon is on the bus."""
    replies = session.liveliness().get(keys(robot).alive, timeout=timeout_s)
    return any(r.ok is not None for r in replies)


#: every robot's liveliness token (``snake/<robot>/alive``)
ALIVE_ALL = "snake/*/alive"


def alive_robots(session: zenoh.Session, timeout_s: float = 1.0) -> tuple[str, ...]:
    """The names of every robot whose daemon's token is on the bus now (sorted): those
    ``snake/*/alive`` answers for within ``timeout_s``."""
    names = set()
    for reply in session.liveliness().get(ALIVE_ALL, timeout=timeout_s):
        if reply.ok is not None:
            parts = str(reply.ok.key_expr).split("/")
            if len(parts) == 3 and parts[0] == "snake" and parts[2] == "alive":
                names.add(parts[1])
    return tuple(sorted(names))


class PendingQuery:
    """One query of a :class:`DeferredService`, answered once by whoever holds it (any
    thread): :meth:`reply` sends the reply bytes and releases the query. A query that is
    dropped unanswered tells the requester there is no answer (it times out)."""

    __slots__ = ("_answered", "_key_expr", "_query", "key", "size_bytes")

    def __init__(self, query: zenoh.Query, key: str, key_expr: zenoh.KeyExpr) -> None:
        self._query = query
        self._key_expr = key_expr
        self.key = key
        self._answered = False
        payload = query.payload
        self.size_bytes = len(payload) if payload is not None else 0

    def payload(self) -> bytes:
        """The payload's bytes (a copy: check :attr:`size_bytes` first)."""
        p = self._query.payload
        return p.to_bytes() if p is not None else b""

    def reply(self, data: bytes) -> bool:
        """Send ``data`` as the JSON reply; False if it could not be sent (the session
        closed, the requester left) or was already answered."""
        if self._answered:
            return False
        self._answered = True
        try:
            self._query.reply(self._key_expr, bytes(data), encoding=JSON)
            return True
        except zenoh.ZError as exc:
            log.warning("reply on %s not sent: %s", self.key, short_error(str(exc)))
            return False
        finally:
            try:
                self._query.drop()
            except zenoh.ZError:  # pragma: no cover - already released
                pass


class DeferredService:
    """A queryable whose handler need not answer at once: ``handler(PendingQuery)`` runs
    on the queryable's zenoh thread, reads the size before it reads the payload, and
    either replies there or hands the :class:`PendingQuery` on (to a worker, to the
    daemon's reply thread) to be answered later. A handler that raises is counted in
    :attr:`failed` and the query is answered with the error text."""

    def __init__(self, session: zenoh.Session, key: str,
                 handler: Callable[[PendingQuery], None]) -> None:
        self.key = key
        self.handled = 0
        self.failed = 0
        self._handler = handler
        self._key_expr = zenoh.KeyExpr(key)
        self._closed = False
        self._queryable = session.declare_queryable(key, self._on_query)

    _counts_itself = False  # Service counts a query before its reply goes out

    def _on_query(self, query: zenoh.Query) -> None:
        if self._closed:  # queued before the undeclare: no answer (the requester times out)
            query.drop()
            return
        pending = PendingQuery(query, self.key, self._key_expr)
        try:
            self._handler(pending)
            if not self._counts_itself:
                self.handled += 1
        except Exception as exc:
            self.failed += 1
            if not isinstance(exc, SnakectlError):
                log.exception("handler of the queryable on %s failed", self.key)
            if not pending._answered:
                pending._answered = True
                try:
                    query.reply_err(f"{type(exc).__name__}: {exc}".encode("utf-8", "replace"),
                                    encoding=zenoh.Encoding.TEXT_PLAIN)
                except zenoh.ZError:
                    pass
                query.drop()

    def close(self) -> None:
        """Undeclare; queries already handed on may still be answered."""
        self._closed = True
        self._queryable.undeclare()


class Service(DeferredService):
    """A queryable on one key: ``handler(payload) -> reply`` for every query.

    The handler gets the query's payload bytes (``b""`` when it has none) and returns the
    reply bytes, sent as JSON. If it raises, the query gets an error reply carrying the
    exception's type and text (:class:`ZenohRemoteError` at the requester), the failure is
    counted in :attr:`failed`, and the service keeps answering.
    """

    def __init__(self, session: zenoh.Session, key: str,
                 handler: Callable[[bytes], bytes]) -> None:
        def answer(q: PendingQuery) -> None:
            reply = handler(q.payload())
            if not isinstance(reply, bytes | bytearray):
                raise TypeError(f"the handler returned {type(reply).__name__}, not bytes")
            self.handled += 1  # before the reply: a requester that has it sees the count
            q.reply(bytes(reply))

        super().__init__(session, key, answer)

    _counts_itself = True


def serve_deferred(session: zenoh.Session, key: str,
                   handler: Callable[[PendingQuery], None]) -> DeferredService:
    """Declare a queryable answered through :class:`PendingQuery` (see
    :class:`DeferredService`)."""
    return DeferredService(session, key, handler)
