"""Anti-entropy gossip, the half of the core that keeps every robot's books equal.

Every state a peer sends carries a digest of its books (`swarmd.books.DigestKeeper`). A
digest that differs from ours for `DIGEST_SETTLE_S`, a peer that counts again after an
absence (a healed split, a restart), or `CoreSettings.sync_period` of quiet asks for a fetch
(`Fetch`), at most every `MIN_FETCH_INTERVAL_S`; a peer's fetch is answered from our books
with the bytes each record came in, so signatures travel unchanged. `AgentCore` owns the
state; this mixin holds the rules.
"""

from __future__ import annotations

from typing import TypeVar

from protocol import codec, keys
from protocol.models import Event, OperatorCommand, Zone
from swarmd.books import CommandBook, DigestKeeper, EventBook
from swarmd.effects import Effect, Fetch, Reply
from swarmd.peers import MAX_PEERS
from swarmd.settings import CoreSettings
from swarmd.zones import ZoneBook

# After a peer (re)appears, wait this long before fetching its books, so a burst of
# liveliness changes (a healed split) costs one fetch.
RESYNC_DEBOUNCE_S = 0.5
# A peer's digest may differ for a moment while an event is on its way to both of us; only
# a difference that lasts this long asks for a fetch, and fetches are this far apart at least.
DIGEST_SETTLE_S = 1.0
MIN_FETCH_INTERVAL_S = 2.0
# Replies to one anti-entropy query, at most (see `Gossip._answer`).
ANSWER_LIMIT = 1000
_GOLDEN = (5**0.5 - 1) / 2
_R = TypeVar("_R")


class Gossip:
    """Digests compared, fetches due, books served (see the module docstring)."""

    settings: CoreSettings
    _events: EventBook
    _commands: CommandBook
    _zones: ZoneBook
    _digest: DigestKeeper
    _wire: dict[tuple[str, str], bytes]
    _differs_since: dict[str, float]
    _answers_served: int
    _counted: tuple[str, ...]
    _resync_at: float | None
    _next_sync: float | None
    _last_fetch: float

    def digest(self) -> str:
        """The digest of this agent's books (`swarmd.books.books_digest`, kept per change)."""
        return self._digest.text

    def _compare_digest(self, agent: str, digest: str, now: float) -> None:
        if digest == self.digest():
            self._differs_since.pop(agent, None)
        elif agent not in self._differs_since and len(self._differs_since) < MAX_PEERS:
            self._differs_since[agent] = now

    def _answer(self, what: str) -> list[Effect]:
        """Everything asked for, or, past `ANSWER_LIMIT`, that many from a place that moves
        on by a golden-ratio stride of the book with every answer: the work per query stays
        bounded, and a peer whose fetches keep finding different books gets every part of
        ours within a few fetches (whoever else asks in between)."""
        swarm = self.settings.swarm
        if what == "events":
            items: list[tuple[str, bytes]] = [
                (keys.event_key(swarm, e.id), self._stored_wire("event", e.id, e))
                for e in self._windowed(self._events.all())
            ]
        elif what == "zones":
            items = [
                (keys.zone_key(swarm, z.id), self._stored_wire("zone", z.id, z))
                for z in self._windowed(self._zones.all())
            ]
        else:
            items = [
                (keys.command_key(swarm, c.operator), self._stored_wire("cmd", c.operator, c))
                for c in self._windowed(self._commands.latest())
            ]
        return [Reply(key, payload) for key, payload in items]

    def _windowed(self, records: list[_R]) -> list[_R]:
        if len(records) <= ANSWER_LIMIT:
            return records
        self._answers_served += 1
        start = int((self._answers_served * _GOLDEN) % 1.0 * len(records))
        window = records[start : start + ANSWER_LIMIT]
        return window + records[: ANSWER_LIMIT - len(window)]

    def _stored_wire(self, kind: str, key: str, message: Event | OperatorCommand | Zone) -> bytes:
        """The bytes `message` came in; its plain encoding if it was given to the core
        directly (a test, a scenario's initial books), never re-signed by us."""
        wire = self._wire.get((kind, key))
        return wire if wire is not None else codec.encode(message)

    def _sync_due(self, now: float, counting: tuple[str, ...]) -> list[Effect]:
        returned = set(counting) - set(self._counted)
        self._counted = tuple(counting)
        if returned and self._resync_at is None:
            # A peer counts again (a healed split, a restart): each side may hold events and
            # commands the other missed, whether or not liveliness noticed the outage.
            self._resync_at = now + RESYNC_DEBOUNCE_S
        if self._next_sync is None:
            self._next_sync = now + self.settings.sync_period
        settled = [a for a, since in self._differs_since.items() if now - since >= DIGEST_SETTLE_S]
        reason = None
        if settled and now - self._last_fetch >= MIN_FETCH_INTERVAL_S:
            reason = f"books differ from {', '.join(sorted(settled)[:3])}"
        elif self._resync_at is not None and now >= self._resync_at:
            reason = "peer returned"
        elif now >= self._next_sync:
            reason = "periodic"
        if reason is None:
            return []
        self._next_sync = now + self.settings.sync_period
        self._resync_at = None
        self._last_fetch = now
        self._differs_since.clear()
        return [Fetch(reason)]
