"""What a partition run records: a `Mark` per step with what should follow from it, which
agents can still reach each other, and what each daemon's store holds at the end."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol import codec
from protocol.models import Event, OperatorCommand
from protocol.signed import unwrap
from swarmd.store import read_records


@dataclass
class Mark:
    """One thing that happened, and what should follow from it.

    `expect` holds `separated` ([a, b]: a must stop counting b), `joined` ([a, b]: a must
    count b), `events` ({agent: n}: events_known >= n) and `commands` ({agent: id}).
    """

    t: float
    rel: float
    do: str
    detail: str
    expect: dict[str, Any] = field(default_factory=dict)
    error: str | None = None


@dataclass
class StoreCheck:
    agent: str
    events: list[str]
    commands: dict[str, str]
    undecodable: list[str]


def connected(members: Iterable[str], hears: dict[str, set[str]], start: str) -> set[str]:
    """Agents reachable from `start` over links that work both ways."""
    members = set(members)
    seen = {start}
    todo = [start]
    while todo:
        agent = todo.pop()
        for other in members - seen:
            if other in hears[agent] and agent in hears[other]:
                seen.add(other)
                todo.append(other)
    return seen


def read_store(agent: str, root: Path) -> StoreCheck:
    """What `agent`'s store under `root` holds: event ids, each operator's command id, and
    the records that do not decode."""
    events, commands, bad = [], {}, []
    for (kind, key), record in sorted(read_records(root).items()):
        try:
            if kind == "event":
                events.append(codec.decode(unwrap(record.wire), Event).id)
            else:
                command = codec.decode(unwrap(record.wire), OperatorCommand)
                commands[command.operator] = command.id
        except codec.DecodeError:
            bad.append(f"{kind}/{key}")
    return StoreCheck(agent, events, commands, bad)
