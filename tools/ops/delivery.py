"""Confirmed delivery of what `swarmctl` puts (events, operator commands, zones).

A Zenoh put is fire-and-forget: one from a session whose links or the daemons' subscriptions
are not yet known reaches nobody, and nothing says so. After the put, `deliver` asks the
daemons' books (what each has accepted and writes to its store in the tick's group commit;
the queries they answer for anti-entropy: `events_query`, `commands_query`, `zones_query`)
until one daemon answers with the message or a newer revision of it, putting it again once
a second, for at most `wait_s`; past that it raises `NotDeliveredError` (exit code 3), so a
script can tell "the swarm has it" from "maybe lost". No swarm reachable at all stays the
usage error it was (exit code 2, `require_swarm`): nothing was sent.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, ClassVar, Protocol, TypeVar

import zenoh

from tools.errors import UserError
from tools.ops.client import publish

RESEND_S = 1.0
POLL_S = 0.1
QUERY_TIMEOUT_S = 1.0


class NotDeliveredError(UserError):
    """No daemon confirmed holding what was sent: exit code 3 (a usage error is 2)."""

    exit_code: ClassVar[int] = 3


def wait_for(wait_s: float, no_wait: bool) -> float | None:
    """The `wait_s` to give `deliver` from the `--wait-s` and `--no-wait` options."""
    return None if no_wait else wait_s


def confirmation(took: float | None) -> str:
    """What a command's output line adds about the confirmation ('' when not waiting)."""
    return "" if took is None else f" (held by a daemon after {took:.1f} s)"


class Replica(Protocol):
    """An event, a command or a zone: whether one replica replaces another."""

    def supersedes(self, other: Any, /) -> bool: ...


M = TypeVar("M", bound=Replica)


def held(sent: Replica, stored: Replica | None) -> bool:
    """Whether a store holds `sent` or something newer (`stored` is its winning replica)."""
    return stored is not None and not sent.supersedes(stored)


def deliver_replica(
    session: zenoh.Session,
    key: str,
    payload: bytes,
    sent: M,
    stored: Callable[[float], M | None],
    what: str,
    wait_s: float | None,
) -> float | None:
    """`deliver` `sent`, confirmed when `stored(query_timeout)` (the winning replica the
    daemons' books answer for it) is `held`."""
    return deliver(session, key, payload, lambda timeout: held(sent, stored(timeout)), what, wait_s)


def deliver(
    session: zenoh.Session,
    key: str,
    payload: bytes,
    confirmed: Callable[[float], bool],
    what: str,
    wait_s: float | None,
) -> float | None:
    """Put `payload` on `key`; with `wait_s`, until `confirmed(query_timeout)` says a daemon
    holds it, putting it again every `RESEND_S`.

    Returns the seconds until the confirmation (None when not waiting).

    Raises:
        NotDeliveredError: nobody confirmed within `wait_s` seconds.
        ValueError: `wait_s` is not a positive finite number.
    """
    publish(session, key, payload)
    if wait_s is None:
        return None
    if not (0.0 < wait_s < float("inf")):
        raise ValueError(f"wait_s must be a positive finite number of seconds, got {wait_s!r}")
    start = time.monotonic()
    deadline = start + wait_s
    resend = start + RESEND_S
    sends = 1
    while True:
        now = time.monotonic()
        if confirmed(max(0.05, min(QUERY_TIMEOUT_S, deadline - now))):
            return time.monotonic() - start
        now = time.monotonic()
        if now >= deadline:
            raise NotDeliveredError(
                f"{what} not delivered: no daemon confirmed holding it within {wait_s:g} s "
                f"(sent {sends} times); check 'swarmctl peers'"
            )
        if now >= resend:
            publish(session, key, payload)
            sends += 1
            resend = now + RESEND_S
        time.sleep(POLL_S)


__all__ = [
    "NotDeliveredError",
    "Replica",
    "confirmation",
    "deliver",
    "deliver_replica",
    "held",
    "wait_for",
]
