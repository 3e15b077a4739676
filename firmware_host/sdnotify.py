"""systemd's notification protocol, the little the daemon needs: ``READY=1`` once it is
built, ``WATCHDOG=1`` from the control loop, ``STOPPING=1`` on the way down.

A datagram to the unix socket named by ``$NOTIFY_SOCKET`` (a path, or ``@name`` for the
abstract namespace), as ``sd_notify(3)`` sends it; no dependency. Every send is
non-blocking (``MSG_DONTWAIT``) and never raises: a full socket buffer or a manager that
went away costs one failed ``sendto`` and is counted in :attr:`SdNotify.dropped`, so the
loop cannot be held up by it. Without ``$NOTIFY_SOCKET`` (not started by systemd) nothing
is sent. The watchdog interval is ``$WATCHDOG_USEC`` (when ``$WATCHDOG_PID`` is unset or
this process); :meth:`SdNotify.watchdog` pings at a quarter of it, by the time it is given.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Mapping


class SdNotify:
    """The notification socket of this service, or nothing (see the module doc)."""

    def __init__(self, address: str | None, watchdog_s: float | None) -> None:
        self.address = address
        self.watchdog_s = watchdog_s
        self.sent = 0
        self.dropped = 0
        self._next_ping = float("-inf")
        self._sock: socket.socket | None = None
        if address:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)
            self._target = "\0" + address[1:] if address.startswith("@") else address

    @classmethod
    def from_environ(cls, environ: Mapping[str, str] | None = None) -> SdNotify:
        """From ``$NOTIFY_SOCKET``, ``$WATCHDOG_USEC`` and ``$WATCHDOG_PID``; a malformed
        watchdog value means no watchdog (systemd never sets one)."""
        env = os.environ if environ is None else environ
        address = env.get("NOTIFY_SOCKET") or None
        watchdog_s = None
        pid = env.get("WATCHDOG_PID")
        try:
            usec = int(env.get("WATCHDOG_USEC", "0"))
            if usec > 0 and (pid is None or int(pid) == os.getpid()):
                watchdog_s = usec / 1e6
        except ValueError:
            pass
        return cls(address, watchdog_s)

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def notify(self, text: str) -> bool:
        """Send one notification (``READY=1``, ``STATUS=...``); whether it went out."""
        if self._sock is None:
            return False
        try:
            self._sock.sendto(text.encode("utf-8", "replace"), socket.MSG_DONTWAIT,
                              self._target)
        except OSError:  # buffer full, nobody listening: never the loop's problem
            self.dropped += 1
            return False
        self.sent += 1
        return True

    def watchdog(self, t_s: float) -> bool:
        """From the loop, every cycle: ``WATCHDOG=1`` if a quarter of the interval has
        passed since the last ping (``t_s`` on the loop's clock); whether one was sent."""
        if self.watchdog_s is None or self._sock is None or t_s < self._next_ping:
            return False
        self._next_ping = t_s + self.watchdog_s / 4.0
        return self.notify("WATCHDOG=1")

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
