"""MAVLink's command protocol, sans I/O: COMMAND_LONG out, COMMAND_ACK in, retries.

One command per id in flight (an ACK names only the id). Results go to the submitter's
callback: a MAV_RESULT, or None when no ACK came after every attempt.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from swarmd.vehicle.ardurover import RESULT_NAMES
from swarmd.vehicle.base import DriverCounters

log = logging.getLogger("swarmd.vehicle.mavlink")

ResultCallback = Callable[[int | None], None]


@dataclass
class PendingCommand:
    command: int
    params: tuple[float, float, float, float, float, float, float]
    label: str
    on_result: ResultCallback | None = None
    timeout_s: float | None = None
    # None: the queue's own number of attempts.
    max_attempts: int | None = None
    attempts: int = 0
    sent_at: float = 0.0


class CommandQueue:
    """Commands waiting, in flight, and their retries; `pump` returns what to send now."""

    def __init__(self, timeout_s: float, attempts: int, counters: DriverCounters) -> None:
        self.timeout_s = timeout_s
        self.attempts = attempts
        self.counters = counters
        self._queue: deque[PendingCommand] = deque()
        self._inflight: dict[int, PendingCommand] = {}

    def submit(
        self,
        command: int,
        params: Iterable[float],
        label: str,
        on_result: ResultCallback | None = None,
        timeout_s: float | None = None,
        max_attempts: int | None = None,
    ) -> None:
        p = (*tuple(params), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)[:7]
        self._queue.append(
            PendingCommand(command, p, label, on_result, timeout_s, max_attempts)  # type: ignore[arg-type]
        )

    def cancel(self, commands: Iterable[int]) -> None:
        """Forget queued and in-flight commands of these ids (their callbacks never run)."""
        ids = set(commands)
        self._queue = deque(c for c in self._queue if c.command not in ids)
        for cmd_id in ids:
            self._inflight.pop(cmd_id, None)

    def pending(self, command: int) -> bool:
        return command in self._inflight or any(c.command == command for c in self._queue)

    def pump(self, now: float, target: tuple[int, int], link_alive: bool) -> list[Any]:
        """COMMAND_LONGs due now: first sends, and retries of those without an ACK."""
        out: list[Any] = []
        for cmd_id, cmd in list(self._inflight.items()):
            timeout = cmd.timeout_s if cmd.timeout_s is not None else self.timeout_s
            if now - cmd.sent_at < timeout:
                continue
            if cmd.attempts >= self._attempts(cmd):
                del self._inflight[cmd_id]
                log.warning("mavlink: %s: no COMMAND_ACK after %d tries", cmd.label, cmd.attempts)
                self.counters.count("command_timeout")
                if cmd.on_result is not None:
                    cmd.on_result(None)
            elif link_alive:
                out.append(self._message(cmd, now, target))
        waiting: deque[PendingCommand] = deque()
        while self._queue:
            cmd = self._queue.popleft()
            if cmd.command in self._inflight:
                waiting.append(cmd)
                continue
            self._inflight[cmd.command] = cmd
            out.append(self._message(cmd, now, target))
        self._queue = waiting
        return out

    def _attempts(self, cmd: PendingCommand) -> int:
        return cmd.max_attempts if cmd.max_attempts is not None else self.attempts

    @staticmethod
    def _message(cmd: PendingCommand, now: float, target: tuple[int, int]) -> Any:
        # confirmation counts retransmissions (MAVLink command protocol).
        confirmation = cmd.attempts
        cmd.attempts += 1
        cmd.sent_at = now
        return mavlink2.MAVLink_command_long_message(
            target[0], target[1], cmd.command, confirmation, *cmd.params
        )

    def on_ack(self, msg: Any, now: float, source_system: int) -> None:
        target_system = getattr(msg, "target_system", 0)
        if target_system not in (0, source_system):
            self.counters.count("ack_for_other")
            return
        cmd = self._inflight.get(int(msg.command))
        if cmd is None:
            return
        result = int(msg.result)
        timeout = cmd.timeout_s if cmd.timeout_s is not None else self.timeout_s
        if result == mavlink2.MAV_RESULT_IN_PROGRESS:
            cmd.sent_at = now
            return
        if result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED and cmd.attempts < self._attempts(
            cmd
        ):
            cmd.sent_at = now - timeout + 0.2
            return
        del self._inflight[cmd.command]
        name = RESULT_NAMES.get(result, str(result))
        if result == mavlink2.MAV_RESULT_ACCEPTED:
            log.debug("mavlink: %s accepted", cmd.label)
        else:
            log.warning("mavlink: %s refused: %s", cmd.label, name)
            self.counters.count("command_refused")
        if cmd.on_result is not None:
            cmd.on_result(result)
