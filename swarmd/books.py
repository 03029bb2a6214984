"""The replicated sets every agent keeps: known events and active operator commands.

Pure logic: which message wins. Persistence is the shell's (`swarmd.store`). Every replica
applies the same rules (`Event.supersedes`, `OperatorCommand.supersedes`), so replicas that
saw the same messages in any order end in the same state.
"""

from __future__ import annotations

from collections.abc import Iterable
from enum import StrEnum

from protocol.models import Event, OperatorCommand


class Outcome(StrEnum):
    NEW = "new"
    UPDATED = "updated"
    DUPLICATE = "duplicate"
    STALE = "stale"

    @property
    def changed(self) -> bool:
        return self in (Outcome.NEW, Outcome.UPDATED)


class EventBook:
    def __init__(self, events: Iterable[Event] = ()) -> None:
        self._events: dict[str, Event] = {}
        for event in events:
            self.offer(event)

    def offer(self, event: Event) -> Outcome:
        current = self._events.get(event.id)
        if current is None:
            self._events[event.id] = event
            return Outcome.NEW
        if event == current:
            return Outcome.DUPLICATE
        if event.supersedes(current):
            self._events[event.id] = event
            return Outcome.UPDATED
        return Outcome.STALE

    def get(self, event_id: str) -> Event | None:
        return self._events.get(event_id)

    def all(self) -> list[Event]:
        return [self._events[k] for k in sorted(self._events)]

    def active(self) -> list[Event]:
        return [e for e in self.all() if e.status == "active"]

    def __len__(self) -> int:
        return len(self._events)


class CommandBook:
    """The latest command per operator; a `clear` removes that operator's regions."""

    def __init__(self, commands: Iterable[OperatorCommand] = ()) -> None:
        self._latest: dict[str, OperatorCommand] = {}
        for command in commands:
            self.offer(command)

    def offer(self, command: OperatorCommand) -> Outcome:
        current = self._latest.get(command.operator)
        if current is None:
            self._latest[command.operator] = command
            return Outcome.NEW
        if command == current:
            return Outcome.DUPLICATE
        if command.supersedes(current):
            self._latest[command.operator] = command
            return Outcome.UPDATED
        return Outcome.STALE

    def latest(self) -> list[OperatorCommand]:
        return [self._latest[k] for k in sorted(self._latest)]

    def active(self) -> list[OperatorCommand]:
        return [c for c in self.latest() if c.action == "set"]
