"""What the core asks its shell to do. The shell carries these out and does nothing else.

`AgentCore.feed` returns a list of these for every input, in the order they must be carried
out. A shell handles each with a `match` over the union and `assert_never`, so adding an
effect is a type error in every shell until it is handled.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from protocol.models import AgentState, CkUpdate, Event, OperatorCommand, Zone
from swarmd.vehicle.base import VehicleCommand

LogLevel = Literal["debug", "info", "warning", "error"]


@dataclass(frozen=True)
class Persist:
    """Store this admitted event, command or zone, as the bytes it came in (`wire`, its signature
    included), so a restart keeps it. A failed write is the store's to retry; the core has
    already obeyed the record (a DD must be avoided even on a full disk)."""

    record: Event | OperatorCommand | Zone
    wire: bytes


@dataclass(frozen=True)
class Publish:
    """Put `message` on `key` (our own c_k and state)."""

    key: str
    message: AgentState | CkUpdate


@dataclass(frozen=True)
class Relay:
    """Re-announce these received bytes, unchanged, with the `key` they came on: an event or
    command this agent just learned, once, so it reaches peers its sender could not reach.
    The shell puts them on its own relay key (`protocol.keys.relay_key`); the bytes stay the
    originator's, signature included."""

    key: str
    payload: bytes


@dataclass(frozen=True)
class Reply:
    """Answer the query being fed with `payload` on `key` (one reply per stored item)."""

    key: str
    payload: bytes


@dataclass(frozen=True)
class Drive:
    """Send this command to the vehicle."""

    command: VehicleCommand


@dataclass(frozen=True)
class Control:
    """An operator's control request was admitted: hold the vehicle, or let it drive again."""

    action: Literal["hold", "resume"]
    operator: str


@dataclass(frozen=True)
class Fetch:
    """Ask the peers for the events and commands they know (anti-entropy)."""

    reason: str


@dataclass(frozen=True)
class Rejected:
    """An input was not applied; the core's state is as it was before it.

    `reason` is a stable code (``<kind>:<why>``, e.g. ``ck:stale_seq``,
    ``event:decode:sigma``) that the shell counts; `detail` is for the log.
    """

    reason: str
    detail: str


@dataclass(frozen=True)
class Log:
    level: LogLevel
    message: str


Effect = Persist | Publish | Relay | Reply | Drive | Control | Fetch | Rejected | Log

__all__ = [
    "Control",
    "Drive",
    "Effect",
    "Fetch",
    "Log",
    "LogLevel",
    "Persist",
    "Publish",
    "Rejected",
    "Relay",
    "Reply",
]
