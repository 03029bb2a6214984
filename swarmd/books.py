"""The replicated sets every agent keeps: known events and active operator commands.

Pure logic: which message wins. Persistence is the shell's (`swarmd.store`). Every replica
applies the same rules (`Event.supersedes`, `OperatorCommand.supersedes`), so replicas that
saw the same messages in any order end in the same state.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable
from enum import StrEnum
from typing import ClassVar

from agents.roles import EventSpec, RegionSpec, Role, Target, compose_target
from agents.targets import seed_from_id
from protocol.models import Event, OperatorCommand, Zone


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

    def preview(self, event: Event) -> Outcome:
        """What `offer` would answer, without changing the book."""
        current = self._events.get(event.id)
        if current is None:
            return Outcome.NEW
        if event == current:
            return Outcome.DUPLICATE
        return Outcome.UPDATED if event.supersedes(current) else Outcome.STALE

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

    def preview(self, command: OperatorCommand) -> Outcome:
        """What `offer` would answer, without changing the book."""
        current = self._latest.get(command.operator)
        if current is None:
            return Outcome.NEW
        if command == current:
            return Outcome.DUPLICATE
        return Outcome.UPDATED if command.supersedes(current) else Outcome.STALE

    def get(self, operator: str) -> OperatorCommand | None:
        return self._latest.get(operator)

    def latest(self) -> list[OperatorCommand]:
        return [self._latest[k] for k in sorted(self._latest)]

    def active(self) -> list[OperatorCommand]:
        return [c for c in self.latest() if c.action == "set"]


def region_seed(command_id: str, index: int) -> int:
    """Noise seed every replica derives alike from the command, so all compute one phi."""
    return seed_from_id(f"{command_id}/{index}")


def event_spec(event: Event) -> EventSpec:
    return EventSpec(
        id=event.id,
        kind=event.kind,
        position=event.position,
        sigma=event.sigma,
        weight=event.weight,
    )


def region_specs(command: OperatorCommand) -> list[RegionSpec]:
    specs = []
    for index, region in enumerate(command.regions):
        specs.append(
            RegionSpec(
                points=tuple(region.points or ()),
                polygons=(tuple(region.polygon),) if region.polygon else (),
                seed=region_seed(command.id, index),
                weight=command.weight,
            )
        )
    return specs


def target_from_books(
    role: Role, events: Iterable[Event], commands: Iterable[OperatorCommand]
) -> Target:
    """The target `role` flies for these events and commands: the one function every robot,
    figure, replay and console uses, so what they show is what the robots fly.

    Only active events and `set` commands count; the order of the inputs does not matter.
    Raises ValueError if two events share an id.
    """
    active = [event_spec(e) for e in sorted(events, key=lambda e: e.id) if e.status == "active"]
    regions = [spec for c in commands if c.action == "set" for spec in region_specs(c)]
    return compose_target(role, active, regions)


def item_hash(record: Event | OperatorCommand | Zone) -> int:
    """64 bits that change when an event, command or zone (its body or revision) changes."""
    kind = b"e" if isinstance(record, Event) else (b"z" if isinstance(record, Zone) else b"c")
    digest = hashlib.blake2b(kind + record.model_dump_json().encode(), digest_size=8)
    return int.from_bytes(digest.digest(), "big")


def digest_text(value: int) -> str:
    return f"{value:016x}"


def books_digest(events: EventBook, commands: CommandBook, zones: Iterable[Zone] = ()) -> str:
    """16 hex digits that differ when two replicas' books differ (any event or command, its
    revision or its body): what every agent gossips in its state.

    The XOR of `item_hash` over every event and every operator's latest command, so the core
    keeps it up to date in O(1) per change (`DigestKeeper`) and two replicas that hold the
    same items in any order agree.
    """
    value = 0
    for event in events.all():
        value ^= item_hash(event)
    for command in commands.latest():
        value ^= item_hash(command)
    for zone in zones:  # every zone replica held (`swarmd.zones.ZoneBook.all`)
        value ^= item_hash(zone)
    return digest_text(value)


class DigestKeeper:
    """`books_digest`, kept up to date item by item (O(1) per change, not O(books))."""

    snapshot_exclude: ClassVar[tuple[str, ...]] = ("_text",)

    def __init__(self) -> None:
        self._hashes: dict[tuple[str, str], int] = {}
        self._value = 0
        self._text = (0, digest_text(0))
        """(value, its `digest_text`): the text is read per tick and per state received, made
        once per value (a cache, so a snapshot leaves it out)."""

    def put(self, record: Event | OperatorCommand | Zone) -> None:
        if isinstance(record, OperatorCommand):
            key = ("c", record.operator)
        else:
            key = ("e" if isinstance(record, Event) else "z", record.id)
        new = item_hash(record)
        self._value ^= self._hashes.get(key, 0) ^ new
        self._hashes[key] = new

    @property
    def text(self) -> str:
        value, text = self._text
        if value != self._value:
            text = digest_text(self._value)
            self._text = (self._value, text)
        return text
