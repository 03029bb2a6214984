"""systemd notify protocol (sd_notify) without libsystemd.

The daemon runs as a `Type=notify` unit with `WatchdogSec=`. systemd passes the notification
socket in NOTIFY_SOCKET and the watchdog interval in WATCHDOG_USEC; we speak the datagram
protocol directly so the robot image needs neither libsystemd nor a Python binding for it.

Outside systemd (tests, a developer's shell) NOTIFY_SOCKET is unset and every call is a no-op,
so the daemon can call these unconditionally.
"""

from __future__ import annotations

import contextlib
import errno
import os
import socket
import time
from collections.abc import Callable, Mapping

__all__ = ["Notifier"]


class Notifier:
    """Sends state changes and watchdog pings to the service manager.

    `watchdog()` is meant to be called from the control loop on every tick: it rate-limits
    itself to half the watchdog interval, so when the loop stalls the pings stop and systemd
    restarts the unit. Pinging from a separate thread would hide exactly the stall the
    watchdog is there to catch.
    """

    def __init__(
        self,
        socket_path: str | None,
        watchdog_usec: int | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._address: str | bytes | None = _socket_address(socket_path)
        self.socket_path = socket_path if self._address is not None else None
        self.watchdog_interval: float | None = (
            watchdog_usec / 1e6 if watchdog_usec and watchdog_usec > 0 else None
        )
        self._clock = clock
        self._sock: socket.socket | None = None
        self._last_ping: float | None = None
        self.sent = 0
        self.errors = 0
        self.last_error: str | None = None

    @classmethod
    def from_env(
        cls,
        env: Mapping[str, str] | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> Notifier:
        """Build from NOTIFY_SOCKET, WATCHDOG_USEC and WATCHDOG_PID (default: os.environ)."""
        env = os.environ if env is None else env
        watchdog_usec = _parse_int(env.get("WATCHDOG_USEC"))
        watchdog_pid = _parse_int(env.get("WATCHDOG_PID"))
        # WATCHDOG_PID names the process systemd expects pings from; a child that inherited
        # the environment (e.g. a helper we spawn) must not think the watchdog is its own.
        if watchdog_pid is not None and watchdog_pid != os.getpid():
            watchdog_usec = None
        return cls(env.get("NOTIFY_SOCKET") or None, watchdog_usec, clock=clock)

    @property
    def enabled(self) -> bool:
        return self._address is not None

    @property
    def watchdog_enabled(self) -> bool:
        return self.enabled and self.watchdog_interval is not None

    def ready(self, status: str | None = None) -> bool:
        fields = ["READY=1"]
        if status is not None:
            fields.append(_status_field(status))
        # The watchdog timer already runs during start-up; counting READY as a ping saves a
        # slow start-up from being killed right after it succeeded.
        if self.watchdog_enabled:
            fields.append("WATCHDOG=1")
            self._last_ping = self._clock()
        return self.notify(*fields)

    def status(self, text: str) -> bool:
        return self.notify(_status_field(text))

    def watchdog(self) -> bool:
        """Ping the watchdog if half the interval has passed; True when a ping was sent."""
        if not self.watchdog_enabled:
            return False
        assert self.watchdog_interval is not None
        now = self._clock()
        if self._last_ping is not None and now - self._last_ping < self.watchdog_interval / 2:
            return False
        # Taken before sending so a failing socket still paces its retries instead of
        # trying (and counting an error) on every tick.
        self._last_ping = now
        return self.notify("WATCHDOG=1")

    def stopping(self, status: str | None = None) -> bool:
        fields = ["STOPPING=1"]
        if status is not None:
            fields.append(_status_field(status))
        return self.notify(*fields)

    def notify(self, *fields: str) -> bool:
        """Send raw `KEY=value` fields in one datagram; never raises, counts failures."""
        if self._address is None or not fields:
            return False
        payload = "\n".join(fields).encode("utf-8", errors="replace")
        try:
            if self._sock is None:
                sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
                # A wedged manager must never block the control loop: a full socket queue
                # costs one counted error, not a stalled tick.
                sock.setblocking(False)
                self._sock = sock
            self._sock.sendto(payload, self._address)
        except OSError as exc:
            self.errors += 1
            self.last_error = f"{exc.__class__.__name__}: {exc.strerror or exc}"
            # After ECONNREFUSED/ENOENT the manager's socket was replaced or is gone; a fresh
            # socket next time costs nothing and avoids sticking to a dead one.
            if exc.errno not in (errno.EAGAIN, errno.EWOULDBLOCK):
                self._close_socket()
            return False
        self.sent += 1
        return True

    def close(self) -> None:
        self._close_socket()

    def _close_socket(self) -> None:
        if self._sock is not None:
            with contextlib.suppress(OSError):
                self._sock.close()
            self._sock = None

    def __enter__(self) -> Notifier:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _socket_address(path: str | None) -> str | bytes | None:
    if not path:
        return None
    if path.startswith("@"):
        # Linux abstract namespace: the leading NUL is the address, not a file.
        return b"\0" + path[1:].encode()
    if path.startswith("/"):
        return path
    # vsock: and relative paths are not something a unit on a robot gets; treat as unset
    # rather than guess.
    return None


def _status_field(text: str) -> str:
    # One datagram is newline-separated KEY=value pairs; a newline in the text would start a
    # bogus field.
    return "STATUS=" + " ".join(text.splitlines())


def _parse_int(value: str | None) -> int | None:
    if value is None:
        return None
    try:
        return int(value.strip())
    except ValueError:
        return None
