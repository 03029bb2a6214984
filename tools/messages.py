"""The operator's messages, built one way for `swarmctl` and the console alike.

Pure functions: the caller supplies the time and what the swarm already knows (the current
event, the operator's latest command), so the same inputs make the same message.
"""

from __future__ import annotations

from typing import Any, Literal

from protocol import keys
from protocol.models import Event, OperatorCommand, Region

EventKind = Literal["ee", "dd"]


def default_event_id(kind: str, time_ns: int) -> str:
    """`<kind>-<hex ms>`: unique enough for one operator, readable on a map."""
    return f"{kind}-{time_ns // 1_000_000 % 10**10:x}"


def new_event(
    event_id: str,
    kind: EventKind,
    position: tuple[float, float],
    sigma: float,
    weight: float,
    origin: str,
    time: float,
) -> Event:
    """Revision 0 of a new EE or DD; raises ValueError on a bad id or value."""
    keys.validate_id("event", event_id)
    return Event(
        id=event_id,
        kind=kind,
        status="active",
        position=position,
        sigma=(sigma, sigma),
        weight=weight,
        origin=origin,
        time=time,
        revision=0,
    )


def revised_event(current: Event, origin: str, time: float, **update: Any) -> Event:
    """The next revision of `current` with `update` applied (e.g. status, kind)."""
    data = current.model_dump()
    data.update(update, time=time, revision=current.revision + 1, origin=origin)
    return Event.model_validate(data)


def cleared(current: Event, origin: str, time: float) -> Event:
    return revised_event(current, origin, time, status="cleared")


def converted(current: Event, to: EventKind, origin: str, time: float) -> Event:
    return revised_event(current, origin, time, kind=to, status="active")


def next_command(
    operator: str,
    latest: OperatorCommand | None,
    action: Literal["set", "clear"],
    regions: list[Region],
    weight: float,
    time: float,
    command_id: str | None = None,
) -> OperatorCommand:
    """The operator's next command: its revision follows the latest the swarm holds."""
    revision = 0 if latest is None else latest.revision + 1
    return OperatorCommand(
        id=command_id or f"{operator}-{revision}",
        operator=operator,
        time=time,
        action=action,
        regions=tuple(regions),
        weight=weight,
        revision=revision,
    )
