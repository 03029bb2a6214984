"""The daemon's Zenoh session: config, declarations, non-blocking inboxes and outbox.

Nothing heavy runs on Zenoh's threads: every subscription delivers into a bounded queue
(`CountingRing`, `WakingInbox`) that the control loop drains with `try_recv` (it never
blocks the network thread and keeps the newest messages under a flood), and query replies
land in a bounded deque. Every message one of them pushes out unread is counted
(`SwarmBus.evictions`); anti-entropy fetches what an eviction cost.

Nothing on the control thread waits for the network either: every put goes through an
`Outbox`, a bounded queue that a thread of its own empties. A put that cannot go out now
(a black-holed peer holding the transport, a full queue) costs the loop nothing; it is
counted, and what it carried is repaired by anti-entropy (digests in every state, fetches
of what differs), not retried by blocking. Puts use Zenoh's DROP congestion control for
the same reason: BLOCK waits for the slowest peer, and during a partition that is a peer
that will never answer.

Lifecycle rules from measurement: close the session in a `finally` (exiting with it open
can hang), never close it from a callback, never fork after opening it.
"""

from __future__ import annotations

import collections
import contextlib
import json
import logging
import queue
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import zenoh

from protocol import codec, keys
from protocol.models import AgentState, Message
from swarmd import zenoh_runtime
from swarmd.admission import relay_payload
from swarmd.config import ZenohConfig
from swarmd.fanout import NEAR_CELL, StateFanout, StateInbox, direct

log = logging.getLogger("swarmd.bus")

RING_SIZE = 1024
REPLY_LIMIT = 20000
OUTBOX_LIMIT = 512
"""Puts waiting for the network at most; past it the oldest is dropped (and counted): the
newest state and c_k are worth more than old ones, and events are repaired by gossip."""


def link_tx(lease_ms: int, keep_alive: int) -> dict[str, Any]:
    """Link transmission settings every swarm session shares (one lease everywhere)."""
    return {"lease": lease_ms, "keep_alive": keep_alive}


def unicast_timeouts() -> dict[str, Any]:
    """Zenoh's own link-opening timeouts (10 s). Shorter ones (0.5 s to open, 1 s to accept)
    were tried against splits and left 2 of 16 daemons starting together on 2 cores without
    links (`swarmctl bench bus`): a handshake under load takes longer than that."""
    return {}


def zenoh_config_dict(config: ZenohConfig, swarm: str | None = None) -> dict[str, Any]:
    """The Zenoh JSON config for our settings (a `config_file` replaces it entirely)."""
    multicast: dict[str, Any] = {"enabled": config.multicast}
    if config.multicast:
        multicast["interface"] = config.multicast_interface
        multicast["address"] = config.multicast_address
    data: dict[str, Any] = {
        "mode": config.mode,
        "listen": {"endpoints": list(config.listen)},
        "connect": {
            "endpoints": list(config.connect),
            "retry": {"period_init_ms": 250, "period_max_ms": 1000, "period_increase_factor": 2},
            # A robot that boots before its router (or its peers) keeps dialling instead of
            # exiting: open() returns and the links come up when the others do.
            "exit_on_failure": False,
        },
        "scouting": {"multicast": multicast, "gossip": {"enabled": config.gossip}},
        # One lease everywhere: asymmetric leases were measured to break recovery after heal.
        "transport": {
            "link": {"tx": link_tx(config.lease_ms, config.keep_alive)},
            "unicast": unicast_timeouts(),
        },
    }
    # QoS off: the daemon sets no priorities, and one queue per link instead of eight.
    data["transport"]["unicast"]["qos"] = {"enabled": False}
    if config.transport == "lowlatency":
        data["transport"]["unicast"]["lowlatency"] = True
    # Shared memory off: the daemon puts bytes, never SHM buffers, yet with it on every
    # session maps each peer's SHM segment (/dev/shm/*.zenoh): -0.9 MB RSS per daemon at 16
    # (notes/h-mem-round7.md).
    data["transport"]["shared_memory"] = {"enabled": False}
    if config.tls is not None:
        from swarmd.security import tls_config

        fragment = tls_config(config.tls.ca, config.tls.cert, config.tls.key)
        merge_config(data, fragment)
    if config.acl is not None and swarm is not None:
        from swarmd.security import access_control_config

        data["access_control"] = access_control_config(
            swarm, config.acl.robots, config.acl.operators, config.acl.routers
        )
    return data


def merge_config(into: dict[str, Any], extra: dict[str, Any]) -> None:
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            merge_config(into[key], value)
        else:
            into[key] = value


def open_session(
    config: ZenohConfig, swarm: str | None = None, extra: dict[str, Any] | None = None
) -> zenoh.Session:
    if config.config_file is not None:
        zconfig = zenoh.Config.from_file(str(config.config_file))
    else:
        data = zenoh_config_dict(config, swarm)
        if extra:
            merge_config(data, extra)
        zconfig = zenoh.Config.from_json5(json.dumps(data))
    if config.tls is None and config.config_file is None:
        log.warning(
            "PLAIN TCP: this swarm's traffic is neither encrypted nor authenticated; "
            "anyone on the network can join and command it. Use [zenoh.tls] outside a lab."
        )
    runtime = zenoh_runtime.prepare(config.rx_threads)
    log.info("zenoh runtime %s", runtime)
    return zenoh.open(zconfig)


class Outbox:
    """Puts from the control loop, carried out on a thread of its own.

    `put` never blocks. `dropped` counts puts pushed out by a full queue (the oldest go),
    `failed` puts that Zenoh refused; `sent` those handed to Zenoh.

    The loop and the sending thread share no Python lock: the queue is a deque (whose
    appends and pops are atomic) and the wake-up a `SimpleQueue`, whose `put` is one C call.
    A `Condition` held by both made the loop wait for the sending thread's turn at the GIL
    (`swarmctl bench bus` profile: 5 % of the loop's time in `notify`, once a tick).
    """

    def __init__(self, session: zenoh.Session, limit: int = OUTBOX_LIMIT) -> None:
        self.session = session
        self.limit = limit
        self.sent = 0
        self.sent_inline = 0
        """Puts the caller's thread sent itself (`batch(inline=True)`, `release`)."""
        self._sending = False
        self.dropped = 0
        self.failed = 0
        self._queue: collections.deque[tuple[str, bytes, Any]] = collections.deque()
        # Puts made inside a `batch`, only the loop's thread touches it.
        self._holding: collections.deque[tuple[str, bytes, Any]] = collections.deque()
        self._wake: queue.SimpleQueue[None] = queue.SimpleQueue()
        self._closing = False
        self._held = False
        self.gate: Callable[[list[tuple[str, bytes, Any]]], bool] | None = None
        """Given a batch's puts at its end: True if it keeps them, to `release` them later
        (the daemon's store writer holds them until what they report is durable)."""
        self._thread = threading.Thread(target=self._run, name="swarmd-outbox", daemon=True)
        self._thread.start()

    def put(self, key: str, payload: bytes, publisher: Any = None) -> None:
        if self._closing:
            return
        items = self._queue
        holding = self._holding
        while len(items) + len(holding) >= self.limit:
            try:
                items.popleft()
            except IndexError:  # the sending thread took it meanwhile, or all are held
                if not holding:
                    break
                holding.popleft()
            self.dropped += 1
        if self._held:
            # Not on the queue yet: a sending thread still busy with earlier puts would
            # take it at once, before what the batch waits for (an fsync) is done.
            holding.append((key, payload, publisher))
            return
        items.append((key, payload, publisher))
        self._wake.put(None)

    @contextlib.contextmanager
    def batch(self, inline: bool = False) -> Iterator[None]:
        """Puts inside leave together at the end, with one wake-up of the sending thread: a
        wake-up per put cost the loop more than the put itself (`swarmctl bench bus`
        profile). None leaves before the end, even while the thread is sending others.

        `inline`: the caller's thread sends them itself at the end when the sending thread
        has nothing queued or in hand (so order holds), saving a thread's turn on a busy
        machine (p90 3-11 ms at load 18-35, notes/h-events-round6.md). For a loop that is
        about to idle anyway (between ticks); a put never blocks (congestion control drop).
        """
        self._held = True
        try:
            yield
        finally:
            self._held = False
            self._end_batch(inline)

    def _end_batch(self, inline: bool) -> None:
        holding = self._holding
        if not holding:
            return
        puts = list(holding)
        holding.clear()
        if self.gate is not None and self.gate(puts):
            return
        self.release(puts, inline)

    def release(self, puts: list[tuple[str, bytes, Any]], inline: bool = False) -> None:
        """Send puts a `gate` kept, in their order (from any thread); `inline` as for
        `batch`."""
        if self._closing:
            return
        items = self._queue
        if inline and not items and not self._sending:
            for key, payload, publisher in puts:
                if self._send(key, payload, publisher):
                    self.sent_inline += 1
            return
        for put in puts:
            while len(items) >= self.limit:
                try:
                    items.popleft()
                except IndexError:
                    break
                self.dropped += 1
            items.append(put)
        self._wake.put(None)

    def pending(self) -> int:
        return len(self._queue) + len(self._holding)

    def held(self) -> int:
        """Puts made inside the current `batch` (0 outside one)."""
        return len(self._holding)

    def _send(self, key: str, payload: bytes, publisher: Any) -> bool:
        try:
            if publisher is not None:
                publisher.put(payload)
            else:
                self.session.put(key, payload, congestion_control=zenoh.CongestionControl.DROP)
        except Exception as err:  # a closing session, a key Zenoh refuses: count, go on
            self.failed += 1
            log.debug("put on %s failed: %s", key, err)
            return False
        return True

    def _run(self) -> None:
        items = self._queue
        while True:
            self._wake.get()
            self._sending = True
            while True:
                try:
                    key, payload, publisher = items.popleft()
                except IndexError:
                    break
                if self._send(key, payload, publisher):
                    self.sent += 1
            self._sending = False
            if self._closing:
                return

    def close(self, timeout: float = 0.5) -> None:
        """Send what is queued within `timeout` seconds, then stop (never blocks longer)."""
        self._closing = True
        self._wake.put(None)
        self._thread.join(timeout)


def close_session(session: zenoh.Session) -> None:
    """Close a session; a failure (or a panic inside zenoh) is logged, never raised: the
    process is on its way out and must still exit cleanly.

    Seen once in the TLS test with the lowlatency transport (zenoh 1.10.2):
    ``PanicException: handle should be set`` from `Session.close`.
    """
    try:
        session.close()
    except BaseException as err:  # a pyo3 PanicException derives from BaseException
        if isinstance(err, KeyboardInterrupt | SystemExit):
            raise
        log.warning("zenoh session close failed: %s: %s", type(err).__name__, err)


@dataclass
class Inbound:
    """One received sample or reply, as the loop sees it."""

    key: str
    payload: bytes
    deleted: bool = False
    liveliness: bool = False
    """A liveliness token's appearance (or, with `deleted`, its going away)."""


@dataclass
class ReplyBox:
    replies: collections.deque[Inbound] = field(
        default_factory=lambda: collections.deque(maxlen=REPLY_LIMIT)
    )
    evicted: int = 0
    """Replies pushed out unread by newer ones (anti-entropy asks again)."""
    wake: threading.Event | None = None
    """Set at each reply, so the loop takes a fetch's answers between ticks (a thawed or
    rejoining robot catches up a tick sooner)."""

    def __call__(self, reply: zenoh.Reply) -> None:
        # Runs on a Zenoh thread: only copy bytes into the deque.
        ok = reply.ok
        if ok is not None:
            if len(self.replies) == self.replies.maxlen:
                self.evicted += 1
            self.replies.append(Inbound(str(ok.key_expr), ok.payload.to_bytes()))
            if self.wake is not None:
                self.wake.set()

    def drain(self) -> Iterator[Inbound]:
        while self.replies:
            yield self.replies.popleft()

    def take(self, limit: int) -> Iterator[Inbound]:
        """At most `limit` replies, oldest first."""
        for _ in range(limit):
            if not self.replies:
                return
            yield self.replies.popleft()


class CountingRing:
    """A bounded queue a Zenoh callback fills, newest kept, like a `RingChannel`, but
    counting every message it pushes out unread (`evicted`): no eviction is silent.

    Samples are copied into `Inbound` on the Zenoh thread (a liveliness subscription's
    marked as such); queries are kept as they are, to be answered by the loop.
    """

    def __init__(self, limit: int, liveliness: bool = False) -> None:
        self.queue: collections.deque[Any] = collections.deque(maxlen=limit)
        self.liveliness = liveliness
        self.evicted = 0

    def __call__(self, item: Any) -> None:
        if len(self.queue) == self.queue.maxlen:
            self.evicted += 1
        if isinstance(item, zenoh.Sample):
            item = Inbound(
                str(item.key_expr),
                item.payload.to_bytes(),
                deleted=item.kind == zenoh.SampleKind.DELETE,
                liveliness=self.liveliness,
            )
        self.queue.append(item)

    def try_recv(self) -> Any:
        # Polled every tick and mostly empty: a test, not a raised IndexError.
        queue = self.queue
        return queue.popleft() if queue else None


class WakingInbox:
    """A subscription handler that queues samples and wakes the control loop.

    Events and commands should be acted on as they arrive, not at the next tick; the callback
    (on a Zenoh thread) only copies the bytes, appends and sets the loop's wake-up flag.
    """

    def __init__(self, wake: threading.Event, limit: int) -> None:
        self.wake = wake
        self.queue: collections.deque[Inbound] = collections.deque(maxlen=limit)
        self.overflowed = 0

    def __call__(self, sample: zenoh.Sample) -> None:
        if len(self.queue) == self.queue.maxlen:
            self.overflowed += 1
        self.queue.append(
            Inbound(
                str(sample.key_expr),
                sample.payload.to_bytes(),
                deleted=sample.kind == zenoh.SampleKind.DELETE,
            )
        )
        self.wake.set()

    def try_recv(self) -> Inbound | None:
        queue = self.queue
        return queue.popleft() if queue else None


class SwarmBus:
    """The declarations one agent needs, over one session."""

    def __init__(
        self, session: zenoh.Session, swarm: str, agent: str, near_cell: float = NEAR_CELL
    ) -> None:
        self.session = session
        self.swarm = swarm
        self.agent = agent
        self.wake = threading.Event()
        self.event_inbox = WakingInbox(self.wake, 4 * RING_SIZE)
        self.cmd_inbox = WakingInbox(self.wake, RING_SIZE)
        # Every ring counts what it evicts (`evictions`); the loop reads them through `drain`
        # and `next_query`, by the entity they were declared for.
        self._rings: dict[str, CountingRing] = {
            "ck": CountingRing(RING_SIZE),
            "alive": CountingRing(RING_SIZE, liveliness=True),
            "event_queries": CountingRing(256),
            "cmd_queries": CountingRing(256),
            "zone_queries": CountingRing(256),
            "ctl_queries": CountingRing(64),
        }
        ring = self._rings
        # Remote only: what we publish ourselves must not come back as a peer's message.
        remote = zenoh.Locality.REMOTE
        self.ck_sub = session.declare_subscriber(
            keys.all_ck(swarm), ring["ck"], allowed_origin=remote
        )
        # Peers' states: everyone's at a low rate, the neighbours' at the full rate
        # (`swarmd.fanout`); nobody's on the operators' full-rate key. Its rings count
        # their evictions too.
        self.state_sub = StateInbox(session, swarm, RING_SIZE, make_handler=CountingRing)
        self.event_sub = session.declare_subscriber(keys.all_events(swarm), self.event_inbox)
        self.relay_sub = session.declare_subscriber(
            keys.all_relay(swarm), self.event_inbox, allowed_origin=remote
        )
        self.cmd_sub = session.declare_subscriber(keys.all_commands(swarm), self.cmd_inbox)
        # No-go zones are operators' orders like commands, and as rare: they share its inbox.
        self.zone_sub = session.declare_subscriber(keys.all_zones(swarm), self.cmd_inbox)
        self.alive_sub = session.liveliness().declare_subscriber(
            keys.all_alive(swarm), ring["alive"], history=True
        )
        self.event_queryable = session.declare_queryable(
            keys.events_query(swarm), ring["event_queries"]
        )
        self.cmd_queryable = session.declare_queryable(
            keys.commands_query(swarm), ring["cmd_queries"]
        )
        self.zone_queryable = session.declare_queryable(
            keys.zones_query(swarm), ring["zone_queries"]
        )
        self.ctl_queryable = session.declare_queryable(
            keys.control_key(swarm, agent), ring["ctl_queries"]
        )
        self._ring_of: dict[int, CountingRing] = {
            id(self.ck_sub): ring["ck"],
            id(self.alive_sub): ring["alive"],
            id(self.event_queryable): ring["event_queries"],
            id(self.cmd_queryable): ring["cmd_queries"],
            id(self.zone_queryable): ring["zone_queries"],
            id(self.ctl_queryable): ring["ctl_queries"],
        }
        drop = zenoh.CongestionControl.DROP
        self.ck_pub = session.declare_publisher(keys.ck_key(swarm, agent), congestion_control=drop)
        self.token = session.liveliness().declare_token(keys.alive_key(swarm, agent))
        self.replies = ReplyBox(wake=self.wake)
        self.relay_pub = session.declare_publisher(
            keys.relay_key(swarm, agent), congestion_control=drop
        )
        self._publishers = {
            keys.ck_key(swarm, agent): self.ck_pub,
        }
        self.outbox = Outbox(session)
        self.fanout = StateFanout(
            session, swarm, agent, self.outbox.put, self.state_sub, cell=near_cell
        )

    def evictions(self) -> dict[str, int]:
        """Messages pushed out unread so far, per inbox (and puts the outbox dropped)."""
        rings = {
            "events": self.event_inbox.overflowed,
            "commands": self.cmd_inbox.overflowed,
            "replies": self.replies.evicted,
            "outbox": self.outbox.dropped,
        }
        for name, handler in self._rings.items():
            rings[name] = handler.evicted
        rings["state"] = self.state_sub.evicted
        return rings

    def queries_waiting(self) -> bool:
        """Whether any of our queryables holds a query (one test per tick, not four polls)."""
        rings = self._rings
        return bool(
            rings["event_queries"].queue
            or rings["cmd_queries"].queue
            or rings["zone_queries"].queue
            or rings["ctl_queries"].queue
        )

    def waiting_queryables(self) -> list[tuple[Any, int]]:
        """The queryables to answer from this tick, each with how many queries at most:
        none when no query waits, the common case (`queries_waiting`)."""
        if not self.queries_waiting():
            return []
        return [
            (self.event_queryable, 64),
            (self.cmd_queryable, 64),
            (self.zone_queryable, 64),
            (self.ctl_queryable, 16),
        ]

    def next_query(self, queryable: Any) -> zenoh.Query | None:
        """The oldest query waiting on one of our queryables, or None."""
        source = self._ring_of.get(id(queryable), queryable)
        query: zenoh.Query | None = source.try_recv()
        return query

    def drain(self, subscriber: Any, limit: int) -> Iterator[Inbound]:
        liveliness = subscriber is self.alive_sub
        source = self._ring_of.get(id(subscriber), subscriber)
        for _ in range(limit):
            sample = source.try_recv()
            if sample is None:
                return
            if isinstance(sample, Inbound):
                yield sample
                continue
            yield Inbound(
                str(sample.key_expr),
                sample.payload.to_bytes(),
                deleted=sample.kind == zenoh.SampleKind.DELETE,
                liveliness=liveliness,
            )

    def publish(self, key: str, message: Message, now: float) -> None:
        """Queue a put of our c_k, or of our state on the routes that want it now
        (`swarmd.fanout`); returns at once, whatever the network does."""
        if isinstance(message, AgentState):
            self.fanout.send(message, now)
            return
        self.outbox.put(key, codec.encode(message), self._publishers.get(key))

    def batch(self, inline: bool = False) -> contextlib.AbstractContextManager[None]:
        """Queue the puts made inside, send them together at the end (`Outbox.batch`)."""
        return self.outbox.batch(inline)

    def relay(self, key: str, payload: bytes) -> None:
        """Re-announce an event or command on our relay publisher (queued, never blocks)."""
        self.outbox.put(
            keys.relay_key(self.swarm, self.agent), relay_payload(key, payload), self.relay_pub
        )

    def ask_peers(self, timeout: float = 2.0) -> None:
        """Ask every peer for the events and commands it knows; replies reach `replies`."""
        selectors = (
            keys.events_query(self.swarm),
            keys.commands_query(self.swarm),
            keys.zones_query(self.swarm),
        )
        for selector in selectors:
            self.session.get(
                selector,
                direct(self.replies),
                timeout=timeout,
                consolidation=zenoh.ConsolidationMode.NONE,
            )

    def undeclare(self) -> None:
        self.outbox.close()
        self.fanout.undeclare()
        for name in (
            "token",
            "ck_sub",
            "state_sub",
            "event_sub",
            "relay_sub",
            "relay_pub",
            "cmd_sub",
            "zone_sub",
            "alive_sub",
            "event_queryable",
            "cmd_queryable",
            "zone_queryable",
            "ctl_queryable",
            "ck_pub",
        ):
            entity = getattr(self, name, None)
            if entity is not None:
                try:
                    entity.undeclare()
                except Exception as err:  # undeclaring on a closing session may fail; go on
                    log.debug("undeclare %s: %s", name, err)
