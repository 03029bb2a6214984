"""The simulator's text control port (a `RoverSimulator` mixin): one UDP datagram per
command, one reply each (the commands are in the package docstring).
"""

from __future__ import annotations

import contextlib
import json
import socket
import threading
from dataclasses import asdict

from tools.mavsim.config import SimSnapshot


class ControlPort:
    """`serve_control` opens the port; the simulator's loop calls `_handle_control`."""

    _control: socket.socket | None
    _lock: threading.RLock

    def set_mode_from_rc(self, mode: int | str) -> None:
        raise NotImplementedError

    def set_armed_from_rc(self, armed: bool) -> None:
        raise NotImplementedError

    def drop_link(self, seconds: float) -> None:
        raise NotImplementedError

    def statustexts(self) -> list[str]:
        raise NotImplementedError

    def snapshot(self) -> SimSnapshot:
        raise NotImplementedError

    def serve_control(self, host: str, port: int) -> tuple[str, int]:
        """Open the text control port (see the package docstring); returns its address."""
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind((host, port))
        sock.setblocking(False)
        self._control = sock
        h, p = sock.getsockname()[:2]
        return str(h), int(p)

    def _handle_control(self) -> None:
        assert self._control is not None
        try:
            data, addr = self._control.recvfrom(4096)
        except OSError:
            return
        reply = self.control(data.decode(errors="replace"))
        with contextlib.suppress(OSError):
            self._control.sendto(reply.encode(), addr)

    def control(self, line: str) -> str:
        """Run one control-port command and return its one-line reply (JSON or an error)."""
        words = line.strip().split()
        if not words:
            return "error empty command"
        cmd, args = words[0].lower(), words[1:]
        try:
            with self._lock:
                if cmd == "mode" and len(args) == 1:
                    self.set_mode_from_rc(args[0])
                elif cmd == "arm" and not args:
                    self.set_armed_from_rc(True)
                elif cmd == "disarm" and not args:
                    self.set_armed_from_rc(False)
                elif cmd == "drop" and len(args) == 1:
                    self.drop_link(float(args[0]))
                elif cmd == "state" and not args:
                    pass
                elif cmd == "texts" and not args:
                    return json.dumps(self.statustexts())
                else:
                    return f"error unknown command {line.strip()!r}"
                snap = self.snapshot()
        except ValueError as exc:
            return f"error {exc}"
        return json.dumps(asdict(snap))
