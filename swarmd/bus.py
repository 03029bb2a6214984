"""The daemon's Zenoh session: config, declarations, and non-blocking inboxes.

Nothing heavy runs on Zenoh's threads: every subscription delivers into a `RingChannel`
that the control loop drains with `try_recv` (it never blocks the network thread and keeps
the newest messages under a flood), and query replies land in a bounded deque.
Lifecycle rules from measurement: close the session in a `finally` (exiting with it open
can hang), never close it from a callback, never fork after opening it.
"""

from __future__ import annotations

import collections
import json
import logging
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import Any

import zenoh

from protocol import keys
from swarmd.config import ZenohConfig

log = logging.getLogger("swarmd.bus")

RING_SIZE = 1024
REPLY_LIMIT = 20000


def link_tx(lease_ms: int, keep_alive: int) -> dict[str, Any]:
    """Link transmission settings every swarm session shares (one lease everywhere)."""
    return {"lease": lease_ms, "keep_alive": keep_alive}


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
        "transport": {"link": {"tx": link_tx(config.lease_ms, config.keep_alive)}},
    }
    if config.transport == "lowlatency":
        data["transport"]["unicast"] = {"lowlatency": True, "qos": {"enabled": False}}
    if config.tls is not None:
        from swarmd.security import tls_config

        fragment = tls_config(config.tls.ca, config.tls.cert, config.tls.key)
        _merge(data, fragment)
    if config.acl is not None and swarm is not None:
        from swarmd.security import access_control_config

        data["access_control"] = access_control_config(
            swarm, config.acl.robots, config.acl.operators, config.acl.routers
        )
    return data


def _merge(into: dict[str, Any], extra: dict[str, Any]) -> None:
    for key, value in extra.items():
        if isinstance(value, dict) and isinstance(into.get(key), dict):
            _merge(into[key], value)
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
            _merge(data, extra)
        zconfig = zenoh.Config.from_json5(json.dumps(data))
    if config.tls is None and config.config_file is None:
        log.warning(
            "PLAIN TCP: this swarm's traffic is neither encrypted nor authenticated; "
            "anyone on the network can join and command it. Use [zenoh.tls] outside a lab."
        )
    return zenoh.open(zconfig)


@dataclass
class Inbound:
    """One received sample or reply, as the loop sees it."""

    key: str
    payload: bytes
    deleted: bool = False


@dataclass
class ReplyBox:
    replies: collections.deque[Inbound] = field(
        default_factory=lambda: collections.deque(maxlen=REPLY_LIMIT)
    )

    def __call__(self, reply: zenoh.Reply) -> None:
        # Runs on a Zenoh thread: only copy bytes into the deque.
        ok = reply.ok
        if ok is not None:
            self.replies.append(Inbound(str(ok.key_expr), ok.payload.to_bytes()))

    def drain(self) -> Iterator[Inbound]:
        while self.replies:
            yield self.replies.popleft()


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
        try:
            return self.queue.popleft()
        except IndexError:
            return None


class SwarmBus:
    """The declarations one agent needs, over one session."""

    def __init__(self, session: zenoh.Session, swarm: str, agent: str) -> None:
        self.session = session
        self.swarm = swarm
        self.agent = agent
        self.wake = threading.Event()
        self.event_inbox = WakingInbox(self.wake, 4 * RING_SIZE)
        self.cmd_inbox = WakingInbox(self.wake, RING_SIZE)
        ring = zenoh.handlers.RingChannel
        # Remote only: what we publish ourselves must not come back as a peer's message.
        remote = zenoh.Locality.REMOTE
        self.ck_sub = session.declare_subscriber(
            keys.all_ck(swarm), ring(RING_SIZE), allowed_origin=remote
        )
        self.state_sub = session.declare_subscriber(
            keys.all_state(swarm), ring(RING_SIZE), allowed_origin=remote
        )
        self.event_sub = session.declare_subscriber(keys.all_events(swarm), self.event_inbox)
        self.cmd_sub = session.declare_subscriber(keys.all_commands(swarm), self.cmd_inbox)
        self.alive_sub = session.liveliness().declare_subscriber(
            keys.all_alive(swarm), ring(RING_SIZE), history=True
        )
        self.event_queryable = session.declare_queryable(keys.events_query(swarm), ring(256))
        self.cmd_queryable = session.declare_queryable(keys.commands_query(swarm), ring(256))
        self.ctl_queryable = session.declare_queryable(keys.control_key(swarm, agent), ring(64))
        self.ck_pub = session.declare_publisher(keys.ck_key(swarm, agent))
        self.state_pub = session.declare_publisher(keys.state_key(swarm, agent))
        self.token = session.liveliness().declare_token(keys.alive_key(swarm, agent))
        self.replies = ReplyBox()

    @staticmethod
    def drain(subscriber: Any, limit: int) -> Iterator[Inbound]:
        for _ in range(limit):
            sample = subscriber.try_recv()
            if sample is None:
                return
            if isinstance(sample, Inbound):
                yield sample
                continue
            yield Inbound(
                str(sample.key_expr),
                sample.payload.to_bytes(),
                deleted=sample.kind == zenoh.SampleKind.DELETE,
            )

    def ask_peers(self, timeout: float = 2.0) -> None:
        """Ask every peer for the events and commands it knows; replies reach `replies`."""
        for selector in (keys.events_query(self.swarm), keys.commands_query(self.swarm)):
            self.session.get(
                selector, self.replies, timeout=timeout, consolidation=zenoh.ConsolidationMode.NONE
            )

    def put_reliable(self, key: str, payload: bytes) -> None:
        # Events and commands must not be dropped under load: block rather than drop.
        self.session.put(key, payload, congestion_control=zenoh.CongestionControl.BLOCK)

    def undeclare(self) -> None:
        for name in (
            "token",
            "ck_sub",
            "state_sub",
            "event_sub",
            "cmd_sub",
            "alive_sub",
            "event_queryable",
            "cmd_queryable",
            "ctl_queryable",
            "ck_pub",
            "state_pub",
        ):
            entity = getattr(self, name, None)
            if entity is not None:
                try:
                    entity.undeclare()
                except Exception as err:  # undeclaring on a closing session may fail; go on
                    log.debug("undeclare %s: %s", name, err)
