"""Where a robot's state goes: slowly to every peer, fast to its neighbours and watchers.

Every tick makes a state (`AgentState`, about 400 bytes). Sent to every peer at the tick
rate, N robots receive N(N-1) states per tick, and each is decoded, validated and recorded:
the swarm's size, not the robot's work, sets the cost. What each reader needs:

- every peer: books digests, roles and rough positions. ``agent/<a>/sync`` at `SYNC_HZ`,
  and at once whenever the books, phi or the command change (so digests settle as fast as
  before and anti-entropy fetches only what really differs);
- neighbours (separation): positions at the full rate. ``agent/<a>/near/<x>/<y>`` in a grid
  of `cell` workspace units; a robot subscribes to the 3x3 cells around its own, so every
  peer within ``(1 - HYSTERESIS) * cell`` of it is heard at the full rate;
- operators (`swarmctl watch`, the console, observers): everything at the full rate, but
  only while one listens. ``agent/<a>/state`` is put only while Zenoh's matching status
  says a subscriber matches it (no daemon subscribes to it).

A state nobody would receive is not even encoded.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any

import zenoh

from protocol import codec, keys
from protocol.models import AgentState

log = logging.getLogger("swarmd.bus")

SYNC_HZ = 1.0
"""Rate of the state every peer receives (and at every change of books, phi, command)."""
NEAR_CELL = 0.1
"""Side of a neighbourhood cell, workspace units: peers within 0.09 units are heard at the
full rate (a separation radius must be at most that)."""
HYSTERESIS = 0.1
"""A robot moves its subscriptions to a new cell only once it is this share of a cell past
the old cell's edge, so one that drives along an edge does not redeclare every tick."""
SYNC_SLACK_S = 0.05
"""Tick starts jitter: a sync due a hair later than now is sent now."""

Cell = tuple[int, int]


def cell_of(position: tuple[float, float], cell: float = NEAR_CELL) -> Cell:
    """The grid cell (x, y) of a position in workspace units (clamped into the grid)."""
    return (
        min(max(int(position[0] // cell), 0), keys.MAX_CELL),
        min(max(int(position[1] // cell), 0), keys.MAX_CELL),
    )


def neighbourhood(centre: Cell) -> list[Cell]:
    """The 3x3 cells around `centre` that exist (indices >= 0)."""
    x, y = centre
    return [
        (x + dx, y + dy)
        for dx in (-1, 0, 1)
        for dy in (-1, 0, 1)
        if 0 <= x + dx <= keys.MAX_CELL and 0 <= y + dy <= keys.MAX_CELL
    ]


def left_cell(position: tuple[float, float], current: Cell, cell: float = NEAR_CELL) -> bool:
    """Whether `position` is more than `HYSTERESIS` cells outside cell `current`."""
    margin = HYSTERESIS * cell
    for axis in (0, 1):
        low = current[axis] * cell
        if position[axis] < low - margin or position[axis] > low + cell + margin:
            return True
    return False


class StateInbox:
    """The peers' states as the control loop drains them: the sync subscription and the
    neighbourhood's, each a ring (a flood keeps the newest), behind one `try_recv`."""

    def __init__(
        self,
        session: zenoh.Session,
        swarm: str,
        ring: int,
        make_handler: Callable[[int], Any] | None = None,
    ) -> None:
        """`make_handler(ring)` builds each subscription's handler (Zenoh's `RingChannel`
        by default; the daemon's rings count what they evict, see `evicted`)."""
        self.session = session
        self.swarm = swarm
        self.ring = ring
        self._make_handler = make_handler or zenoh.handlers.RingChannel
        self._handlers: dict[Any, Any] = {}
        self._evicted_before = 0
        self._sources: list[Any] | None = None
        """What `try_recv` polls, in order (None: to be looked up again)."""
        self.sync = self._subscribe(keys.all_sync(swarm))
        self.centre: Cell | None = None
        self.near: dict[Cell, Any] = {}
        self.moves = 0

    def follow(self, position: tuple[float, float], cell: float) -> None:
        """Subscribe to the 3x3 cells around `position` (with hysteresis)."""
        if self.centre is not None and not left_cell(position, self.centre, cell):
            return
        centre = cell_of(position, cell)
        wanted = set(neighbourhood(centre))
        for old in [c for c in self.near if c not in wanted]:
            subscriber = self.near.pop(old)
            handler = self._handlers.pop(id(subscriber), None)
            self._evicted_before += getattr(handler, "evicted", 0)
            _undeclare(subscriber, "near subscriber")
        for new in sorted(wanted - set(self.near)):
            self.near[new] = self._subscribe(keys.all_near(self.swarm, new))
        self.centre = centre
        self._sources = None
        self.moves += 1

    def _subscribe(self, key: str) -> Any:
        handler: Any = self._make_handler(self.ring)
        # A Python handler runs on the Zenoh thread (`direct`): one of its own would be
        # started and stopped at every move of the neighbourhood.
        zenoh_handler = direct(handler) if _is_python_handler(handler) else handler
        subscriber = self.session.declare_subscriber(key, zenoh_handler, allowed_origin=_REMOTE)
        self._handlers[id(subscriber)] = handler
        return subscriber

    @property
    def evicted(self) -> int:
        """States pushed out unread so far (0 with Zenoh's own rings, which do not say)."""
        live = sum(getattr(h, "evicted", 0) for h in self._handlers.values())
        return self._evicted_before + live

    def _source(self, subscriber: Any) -> Any:
        # A Python callback handler is drained itself; Zenoh's rings through the subscriber.
        handler = self._handlers.get(id(subscriber))
        return handler if hasattr(handler, "try_recv") and callable(handler) else subscriber

    def try_recv(self) -> Any:
        # Called for every state and once more per drain: the sources are looked up once
        # per change of subscriptions, not per call.
        sources = self._sources
        if sources is None:
            sources = self._sources = [self._source(s) for s in (self.sync, *self.near.values())]
        for source in sources:
            sample = source.try_recv()
            if sample is not None:
                return sample
        return None

    def undeclare(self) -> None:
        for subscriber in [self.sync, *self.near.values()]:
            _undeclare(subscriber, "state subscriber")
        self.near = {}
        self._sources = None


class StateFanout:
    """Our state's three routes (module docstring); `send` is called once per state."""

    def __init__(
        self,
        session: zenoh.Session,
        swarm: str,
        agent: str,
        put: Any,
        inbox: StateInbox,
        cell: float = NEAR_CELL,
        sync_hz: float = SYNC_HZ,
    ) -> None:
        drop = zenoh.CongestionControl.DROP
        self.session = session
        self.swarm = swarm
        self.agent = agent
        self.cell = cell
        self.sync_period = 1.0 / sync_hz
        self._put = put
        self.inbox = inbox
        self.watch_key = keys.state_key(swarm, agent)
        self.watch_pub = session.declare_publisher(
            self.watch_key, congestion_control=drop, allowed_destination=_REMOTE
        )
        self.watch_match = MatchWatch(self.watch_pub)
        self.sync_key = keys.sync_key(swarm, agent)
        self.sync_pub = session.declare_publisher(self.sync_key, congestion_control=drop)
        self.near_cell: Cell | None = None
        self.near_key = ""
        self.near_pub: Any = None
        self.near_match: MatchWatch | None = None
        self._last_sync = -float("inf")
        self._last_books: tuple[object, ...] | None = None
        self.sent = {"watch": 0, "near": 0, "sync": 0, "skipped": 0}

    def _move_near(self, cell: Cell) -> None:
        if self.near_match is not None:
            self.near_match.undeclare()
        if self.near_pub is not None:
            _undeclare(self.near_pub, "near publisher")
        self.near_key = keys.near_key(self.swarm, self.agent, cell)
        self.near_pub = self.session.declare_publisher(
            self.near_key,
            congestion_control=zenoh.CongestionControl.DROP,
            allowed_destination=_REMOTE,
        )
        self.near_match = MatchWatch(self.near_pub)
        self.near_cell = cell

    def send(self, state: AgentState, now: float) -> None:
        """Queue `state` on the routes that want it now (`now`: monotonic seconds)."""
        self.inbox.follow(state.position, self.cell)
        cell = cell_of(state.position, self.cell)
        if cell != self.near_cell:
            self._move_near(cell)
        routes: list[tuple[str, Any, str]] = []
        if self.watch_match.matching(now):
            routes.append((self.watch_key, self.watch_pub, "watch"))
        if self.near_match is not None and self.near_match.matching(now):
            routes.append((self.near_key, self.near_pub, "near"))
        books = (
            state.digest,
            state.phi_revision,
            state.events_known,
            state.command_id,
            state.role,
        )
        if books != self._last_books or now - self._last_sync >= self.sync_period - SYNC_SLACK_S:
            routes.append((self.sync_key, self.sync_pub, "sync"))
            self._last_sync = now
            self._last_books = books
        if not routes:
            self.sent["skipped"] += 1
            return
        payload = codec.encode(state)
        for key, publisher, name in routes:
            self._put(key, payload, publisher)
            self.sent[name] += 1

    def undeclare(self) -> None:
        for match in (self.watch_match, self.near_match):
            if match is not None:
                match.undeclare()
        for publisher in (self.watch_pub, self.sync_pub, self.near_pub):
            if publisher is not None:
                _undeclare(publisher, "state publisher")
        self.near_pub = None
        self.near_match = None


_REMOTE = zenoh.Locality.REMOTE


MATCH_RECHECK_S = 1.0
"""How often `MatchWatch` asks Zenoh itself, in case a change notice was missed."""


class MatchWatch:
    """Whether a publisher has a remote subscriber now, without asking Zenoh every tick.

    Asking (`matching_status`) cost the loop 8 % of its time at 4 daemons (py-spy,
    notes/h-cost-round3.md): it crosses into Zenoh's routing tables at every state. Zenoh's
    matching listener says when the answer changes instead; the answer is asked again
    every `MATCH_RECHECK_S`, so a lost notice costs at most that much of a watcher's stream.
    """

    def __init__(self, publisher: Any) -> None:
        self.publisher = publisher
        self.listener: Any = None
        try:
            self.listener = publisher.declare_matching_listener(direct(self._changed))
        except Exception as err:  # a closing session: fall back to asking every time
            log.debug("matching listener: %s", err)
        self._matching = _matching(publisher)
        self._checked = -float("inf")

    def _changed(self, status: Any) -> None:  # on a Zenoh thread
        self._matching = bool(status.matching)

    def matching(self, now: float) -> bool:
        """Whether a remote subscriber matches (`now`: monotonic seconds)."""
        if self.listener is None or now - self._checked >= MATCH_RECHECK_S:
            self._matching = _matching(self.publisher)
            self._checked = now
        return self._matching

    def undeclare(self) -> None:
        if self.listener is not None:
            _undeclare(self.listener, "matching listener")
            self.listener = None


def _is_python_handler(handler: Any) -> bool:
    """Whether `handler` is a Python callable, not one of Zenoh's own channels."""
    zenoh_channels = (zenoh.handlers.RingChannel, zenoh.handlers.FifoChannel)
    return callable(handler) and not isinstance(handler, zenoh_channels)


def direct(callback: Callable[[Any], None]) -> Any:
    """`callback` as a Zenoh handler that runs on the Zenoh thread that received the item.

    A plain Python callable given to Zenoh gets a Python thread of its own, started when the
    entity is declared (or the query sent) and stopped when it goes: 390-480 us of the
    calling thread's wall time per `Session.get` and about 800 us per subscriber declared and
    undeclared, against 20 and 6 us direct (/tmp/cost/getmicro.py, notes/h-cost-round3.md).
    The control loop asks peers (three gets) at every anti-entropy fetch and moves its
    neighbourhood subscriptions as the robot drives. Give it only callbacks that copy bytes
    into a deque: the Zenoh thread holds the GIL while they run.
    """
    return zenoh.handlers.Callback(callback, indirect=False)


def _matching(publisher: Any) -> bool:
    """Whether any remote subscriber matches `publisher` now (False if Zenoh cannot say)."""
    try:
        return bool(publisher.matching_status.matching)
    except Exception as err:  # a closing session
        log.debug("matching status: %s", err)
        return False


def _undeclare(entity: Any, what: str) -> None:
    try:
        entity.undeclare()
    except Exception as err:  # undeclaring on a closing session may fail; go on
        log.debug("undeclare %s: %s", what, err)
