"""`swarmd run`: the thin I/O shell around `AgentCore` on one robot.

Per tick, at a fixed rate on the monotonic clock: drain what Zenoh delivered (validate,
persist, hand to the core), read the vehicle, run the core, send its command, publish c_k
and state, ping the systemd watchdog. Every bad message is rejected with a counted, logged
reason; nothing stored is lost. SIGTERM/SIGINT stop the vehicle, undeclare the liveliness
token, close the session and exit 0.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import signal
import threading
import time
from dataclasses import dataclass
from types import FrameType
from typing import Any, assert_never

import zenoh

from protocol import keys
from protocol.models import Event, LoopStats, Zone
from swarmd.bus import Inbound, SwarmBus, close_session, open_session
from swarmd.config import ConfigError, DaemonConfig
from swarmd.core import AgentCore, CoreSettings
from swarmd.effects import (
    Control,
    Drive,
    Effect,
    Fetch,
    Log,
    Persist,
    Publish,
    Rejected,
    Relay,
    Reply,
)
from swarmd.ingress import SOCKET_NAME, Ingress
from swarmd.inputs import CoreInput, LinkChange, Received, Tick, Via
from swarmd.loop_schedule import next_slot
from swarmd.notify import Notifier
from swarmd.percentile import percentile
from swarmd.recorder import NullRecorder, Recorder
from swarmd.signing import UNSIGNED_WARNING
from swarmd.store import LoadReport, Store
from swarmd.store_writer import StoreWriter
from swarmd.vehicle.base import Vehicle
from swarmd.workspace import Workspace

log = logging.getLogger("swarmd")

# Per tick, at most this share of the period goes to incoming messages, in batches.
DRAIN_BUDGET = 0.4
DRAIN_BATCH = 32
# Between ticks, stop taking urgent messages this long before the next tick is due.
URGENT_SLACK_S = 0.005
SYNC_SHARE = 0.25  # of the period: a tick syncs on the writer if the last sync took longer
JITTER_WINDOW = 600
JITTER_EVERY = 10
RECONNECT_S = 3.0
EVICTION_LOG_S = 1.0


@dataclass
class LoopTimer:
    period: float
    ticks: int = 0
    overruns: int = 0
    last_work_s: float = 0.0
    received: int = 0
    received_bytes: int = 0

    def __post_init__(self) -> None:
        self.lateness: collections.deque[float] = collections.deque(maxlen=JITTER_WINDOW)
        self._jitter_ms: float | None = None

    def stats(self, rejected: int) -> LoopStats:
        if self.ticks % JITTER_EVERY == 0 or self._jitter_ms is None:
            # A percentile of the window costs more than the rest of the loop's bookkeeping:
            # once a second is enough for a p99 over a minute.
            lateness = self.lateness
            self._jitter_ms = percentile(lateness, 99.0) * 1e3 if lateness else 0.0
        jitter = self._jitter_ms
        return LoopStats(
            rate_hz=1.0 / self.period,
            ticks=self.ticks,
            overruns=self.overruns,
            jitter_ms_p99=max(0.0, jitter),
            last_tick_ms=self.last_work_s * 1e3,
            rejected=rejected,
            received=self.received,
            received_bytes=self.received_bytes,
        )


def build_vehicle(config: DaemonConfig, workspace: Workspace, frame: object) -> Vehicle:
    if config.vehicle.backend == "mavlink":
        from swarmd.vehicle.mavlink import MavlinkVehicle

        assert config.vehicle.mavlink is not None
        assert frame is not None, "parse_config requires a GeoFrame for MAVLink"
        return MavlinkVehicle(
            config.vehicle.mavlink,
            frame,  # type: ignore[arg-type]
            workspace,
            config.vehicle.model,
        )
    from swarmd.vehicle.sim import SimVehicle

    start = config.vehicle.sim.start_m
    if start is None:
        # A deterministic start per agent id, so a fleet of sim daemons spreads out.
        from swarmd.sim_start import default_start

        start = default_start(config.agent, workspace.width, workspace.height)
    hold = config.vehicle.sim.hold_until_wall
    return SimVehicle(
        config.dynamics.build(workspace),
        workspace,
        workspace.to_units(start),
        config.vehicle.sim.heading,
        # The vehicle runs on the loop's monotonic clock.
        hold_until=None if hold is None else hold - (time.time() - time.monotonic()),
    )


def trust_anchor(config: DaemonConfig) -> str | None:
    """The swarm CA's PEM when signatures are required (None: an unsigned swarm, said in
    one line at start). Raises ConfigError naming the file if it cannot be read."""
    if not config.signatures_required:
        log.warning(UNSIGNED_WARNING)
        return None
    path = config.signature_ca
    assert path is not None  # the config validator guarantees it
    try:
        return path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"[security] ca {path}: {err}") from None


def check_identity(config: DaemonConfig) -> None:
    """Refuse to start on a certificate that peers would refuse: one line, before Zenoh opens.

    Without this an expired or foreign certificate only shows as a swarm of zero peers.
    """
    tls = config.zenoh.tls
    if tls is None:
        return
    from swarmd.security import check_certificate

    check_certificate(tls.cert, tls.ca, key=tls.key, expect_name=config.agent, expect_kind="robot")


class Daemon:
    def __init__(self, config: DaemonConfig) -> None:
        self.config = config
        check_identity(config)
        self.workspace, self.frame = config.workspace.build()
        self.store = Store(config.data_dir)
        self.store.open()
        loaded = self.store.load()
        if loaded.quarantined:
            log.warning("store: %d unreadable files quarantined", len(loaded.quarantined))
        self.settings = CoreSettings.from_config(
            config,
            workspace=self.workspace,
            trust_anchor=trust_anchor(config),
            clock_offset=time.time() - time.monotonic(),
        )
        self.core = AgentCore(self.settings)
        self.writer = StoreWriter(self.store, self._release_held)
        self._restoring = False
        self._fenced_zones = -1  # the core's zones_revision the vehicle's fence was given
        self._loaded = loaded
        self.vehicle = build_vehicle(config, self.workspace, self.frame)
        self.notifier = Notifier.from_env()
        self.timer = LoopTimer(1.0 / config.loop.rate_hz)
        self.stop_requested = threading.Event()
        self.recorder: Recorder = NullRecorder()
        self.bus: SwarmBus | None = None
        self.session: zenoh.Session | None = None
        self._next_connect = 0.0
        self._offline_logged = False
        if config.record.enabled:
            from swarmd.recorder import recorder_for_daemon

            self.recorder = recorder_for_daemon(config, self.core)
        self.rejections: dict[str, int] = {}
        self.evicted: dict[str, int] = {}
        """Messages the bus's inboxes pushed out unread, per inbox, as last logged."""
        self._next_eviction_check = 0.0
        self.ingress: Ingress | None = None
        try:
            self.ingress = Ingress(config.data_dir / SOCKET_NAME)
        except OSError as err:  # a path too long for a Unix socket, a read-only folder
            log.warning("no local ingress socket (%s); only the bus reaches this robot", err)
        self.restore(loaded)

    def restore(self, loaded: LoadReport) -> None:
        """Hand the stored events and commands to the core through the same admission as
        anything received: a tampered or poisoned record is rejected and counted, never
        obeyed, and the peers' copies replace it at the first fetch."""
        now = time.monotonic()
        self._restoring = True
        try:
            for record in loaded.records:
                if record.kind == "event":
                    key = keys.event_key(self.config.swarm, record.key)
                elif record.kind == "zone":
                    key = keys.zone_key(self.config.swarm, record.key)
                else:
                    key = keys.command_key(self.config.swarm, record.key)
                self.feed(Received(key, record.wire, now, "reply"))
        finally:
            self._restoring = False
        log.info(
            "store: restored %d events and %d commands, %d zones from %s",
            len(self.core.events),
            len(self.core.commands.latest()),
            len(self.core.zones),
            self.config.data_dir,
        )
        if self.settings.no_go_zones:
            log.info("%d no-go zones from the config", len(self.settings.no_go_zones))

    # -- inputs in, effects out -------------------------------------------------------------

    def feed(self, item: CoreInput, query: zenoh.Query | None = None) -> None:
        """Every input reaches the core through here (so the recorder sees all of them), and
        every effect the core returns is carried out here, and nothing else."""
        self.recorder.record_input(item)
        effects = self.core.feed(item)
        self.recorder.record_result(item, effects)
        now = item.now
        for effect in effects:
            if query is not None and isinstance(effect, Reply) and self.store.pending:
                # A reply may name a record admitted since the last fsync (an anti-entropy
                # answer lists the books): it leaves once that record is on disk, so no peer
                # holds from us what a crash here would lose. Rare: a query in a tick that
                # admitted something.
                self.store.flush(now)
            self.carry_out(effect, now, query)

    def _release_held(self, puts: list[Any]) -> None:  # the writer's sync is done: they go
        if self.bus is not None:
            self.bus.outbox.release(puts, inline=True)  # the writer's thread is idle now

    def carry_out(self, effect: Effect, now: float, query: zenoh.Query | None) -> None:
        match effect:
            case Persist(record, wire):
                # Queued: one fsync per drain for all (`tick`, `take_urgent`), retried.
                if self._restoring:
                    pass  # what the store itself handed back is already stored
                elif isinstance(record, Event):
                    self.store.put_event(record, wire)
                elif isinstance(record, Zone):
                    self.store.put_zone(record, wire)
                else:
                    self.store.put_command(record, wire)
            case Publish(key, message):
                if self.bus is not None:
                    self.bus.publish(key, message, now)
            case Relay(key, payload):
                if self.bus is not None:
                    self.bus.relay(key, payload)
            case Reply(key, payload):
                if query is not None:
                    try:
                        query.reply(key, payload)
                    except Exception as err:  # a peer that went away mid-reply
                        log.debug("reply on %s failed: %s", key, err)
            case Drive(command):
                self.vehicle.send(command, now)
            case Control(action, _):
                if action == "resume":
                    self.vehicle.request_resume(now)
                else:
                    self.vehicle.stop(now)
            case Fetch(reason):
                if self.bus is not None and self.bus.replies.replies:
                    # The last fetch's answers are still being taken: asking again now
                    # would only push them out unread. The next digest or period asks.
                    log.debug("anti-entropy fetch (%s) deferred: replies pending", reason)
                elif self.bus is not None:
                    log.debug("anti-entropy fetch (%s)", reason)
                    self.bus.ask_peers()
            case Rejected(reason, detail):
                self.count_rejection(reason, detail)
            case Log(level, message):
                getattr(log, level)(message)
            case _:
                assert_never(effect)

    def count_rejection(self, reason: str, detail: str) -> None:
        self.rejections[reason] = self.rejections.get(reason, 0) + 1
        self.recorder.record_rejection(reason, detail)
        count = self.rejections[reason]
        if count <= 5 or count % 1000 == 0:
            log.warning("rejected (%s, %d so far): %s", reason, count, detail)

    def check_evictions(self, now: float) -> None:
        """Log, at most once a second, every message an inbox pushed out unread since the
        last look (never silent; anti-entropy fetches what it cost)."""
        if self.bus is None or now < self._next_eviction_check:
            return
        self._next_eviction_check = now + EVICTION_LOG_S
        current = {**self.bus.evictions(), "held for a sync": self.writer.dropped}
        grown = {k: v - self.evicted.get(k, 0) for k, v in current.items()}
        grown = {k: v for k, v in grown.items() if v > 0}
        if grown:
            self.evicted = current
            log.warning(
                "evicted unread: %s (so far: %s)",
                ", ".join(f"{k} +{v}" for k, v in sorted(grown.items())),
                ", ".join(f"{k} {v}" for k, v in sorted(current.items()) if v),
            )

    @property
    def evicted_total(self) -> int:
        return sum(self.evicted.values())

    @property
    def rejected_total(self) -> int:
        return sum(self.rejections.values())

    def take(self, inbound: Inbound, now: float, via: Via = "put") -> None:
        self.timer.received += 1
        self.timer.received_bytes += len(inbound.payload)
        if inbound.liveliness:
            self.feed(LinkChange(inbound.key, not inbound.deleted, now))
        else:
            self.feed(Received(inbound.key, inbound.payload, now, via))

    def take_local(self, now: float) -> None:
        """What processes on this robot handed us (perception, a tablet on the robot)."""
        if self.ingress is None:
            return
        malformed = self.ingress.malformed
        for key, payload in self.ingress.drain(DRAIN_BATCH):
            self.feed(Received(key, payload, now, "local"))
        for _ in range(self.ingress.malformed - malformed):
            self.count_rejection("ingress:framing", "a datagram that is not <key> NUL <message>")

    def answer_queries(self, bus: SwarmBus, now: float) -> None:
        for queryable, limit in bus.waiting_queryables():
            for _ in range(limit):
                query = bus.next_query(queryable)
                if query is None:
                    break
                payload = query.payload
                body = payload.to_bytes() if payload is not None else b""
                self.feed(Received(str(query.key_expr), body, now, "query"), query)
                del query

    # -- the loop ---------------------------------------------------------------------------

    def drain(self, bus: SwarmBus, now: float) -> None:
        """Hand what arrived to the core, within a time budget so a flood cannot stall the loop.

        Subscriptions are taken in small batches, round robin, most important first. What is
        left waits in its ring for the next tick (under a sustained flood the rings keep the
        newest messages; the periodic anti-entropy fetch recovers any event or command pushed
        out).
        """
        start = time.monotonic()
        budget_end = start + DRAIN_BUDGET * self.timer.period
        self.take_local(now)
        # Live messages first, within half the budget: a few per peer per tick, and they go
        # stale (a c_k older than MAX_LIVE_AGE_S is refused), so a backlog of events or
        # fetched replies must never hold them back (it once did for a minute).
        live_end = start + 0.5 * DRAIN_BUDGET * self.timer.period
        self._round_robin(bus, [bus.alive_sub, bus.ck_sub, bus.state_sub], now, live_end)
        # Then what changes the books, pushed and fetched alike, in turns.
        self._round_robin(bus, [bus.event_inbox, bus.cmd_inbox, bus.replies], now, budget_end)
        self.answer_queries(bus, now)

    def _round_robin(self, bus: SwarmBus, sources: list[Any], now: float, end: float) -> None:
        """Take from `sources` in batches, in turns, until all are empty or `end` passed."""
        active = list(sources)
        while active and time.monotonic() < end:
            still = []
            for source in active:
                taken = 0
                if source is bus.replies:
                    for inbound in bus.replies.take(DRAIN_BATCH):
                        self.take(inbound, now, "reply")
                        taken += 1
                else:
                    for inbound in bus.drain(source, DRAIN_BATCH):
                        self.take(inbound, now)
                        taken += 1
                if taken == DRAIN_BATCH:
                    still.append(source)
            active = still

    def connect(self) -> None:
        """Open the Zenoh session and declare everything; retried later if it cannot open.

        A client-mode robot (LTE, through a router) cannot open a session while the router is
        unreachable; a peer cannot while its listen port is in use or its address is not up
        yet (a robot that boots before its network). It then covers alone, as an isolated
        agent does, and tries again every few seconds. Only a config that Zenoh itself
        refuses (a malformed endpoint) is final and propagates: no retry would fix it.
        """
        try:
            session = open_session(self.config.zenoh, self.config.swarm)
        except zenoh.ZError as err:
            import json

            from swarmd.bus import zenoh_config_dict

            zc = self.config.zenoh
            try:
                if zc.config_file is not None:
                    zenoh.Config.from_file(str(zc.config_file))
                else:
                    zenoh.Config.from_json5(json.dumps(zenoh_config_dict(zc, self.config.swarm)))
            except zenoh.ZError:
                raise err from None
            self._next_connect = time.monotonic() + RECONNECT_S
            if not self._offline_logged:
                log.warning(
                    "%s (%s); covering alone, retrying every %.0f s",
                    "no router reachable" if zc.mode == "client" else "cannot open Zenoh",
                    str(err).splitlines()[0],
                    RECONNECT_S,
                )
                self._offline_logged = True
            return
        self.session = session
        self.bus = SwarmBus(session, self.config.swarm, self.config.agent)
        self.bus.outbox.gate = self.writer.hold
        self.bus.ask_peers()
        if self._offline_logged:
            log.info("router reachable: rejoined the swarm")
            self._offline_logged = False

    def tick(self, now: float) -> None:
        if self.bus is None and now >= self._next_connect:
            self.connect()
        bus = self.bus
        # The tick's puts leave together when it ends, except what the drain published (an
        # event's state with its new phi, relays): that leaves once the drain's records are
        # durable (`sync`; `StoreWriter.hold`), not after the control step. A drain that
        # published nothing keeps the one wake-up per tick.
        with contextlib.ExitStack() as held:
            published = False
            if bus is not None:
                held.enter_context(bus.batch())
                self.drain(bus, now)
                published = bus.outbox.held() > 0
            else:
                self.take_local(now)
            self.sync(SYNC_SHARE * self.timer.period)
            if published and bus is not None:
                held.close()  # the drain's puts go now, the control step's at the end
                held.enter_context(bus.batch())
            self.check_evictions(now)
            vehicle_state = self.vehicle.read(now)
            loop_stats = self.timer.stats(self.rejected_total)
            # The wall time of `now` (the vehicle's read), not of after the drain.
            wall = time.time() - (time.monotonic() - now)
            self.feed(Tick(now, wall, vehicle_state, loop_stats))
        self.refresh_fence()
        self.notifier.watchdog()

    def refresh_fence(self) -> None:
        """Give the vehicle's autopilot the no-go zones as exclusion fences when they change
        (a driver without a fence, such as the in-process simulator, has nothing to do)."""
        if self.core.zones_revision == self._fenced_zones:
            return
        self._fenced_zones = self.core.zones_revision
        set_zones = getattr(self.vehicle, "set_exclusion_zones", None)
        if set_zones is None:
            return
        workspace = self.workspace
        polygons = [
            [workspace.to_metres((float(x), float(y))) for x, y in polygon]
            for polygon in self.core.no_go_zones()
        ]
        try:
            if set_zones(polygons):
                log.info("fence: %d exclusion zones to upload", len(polygons))
        except ValueError as err:
            log.error("fence: zones not uploaded: %s", err)

    def run(self) -> int:
        self.connect()
        try:
            self.vehicle.start(time.monotonic())
            self.notifier.ready(f"agent {self.config.agent} in swarm {self.config.swarm}")
            log.info(
                "swarmd %s/%s running at %.1f Hz",
                self.config.swarm,
                self.config.agent,
                self.config.loop.rate_hz,
            )
            self._loop()
        finally:
            self.notifier.stopping()
            now = time.monotonic()
            self.writer.close()  # its last sync, and the puts that waited for it
            if self.store.pending and not self.store.flush():
                # Peers hold them and serve them at the next start's fetch.
                log.warning("store: %d records not written at exit", self.store.pending)
            try:
                self.vehicle.stop(now)
                self.vehicle.close()
            except Exception as err:
                log.error("vehicle stop failed: %s", err)
            if self.bus is not None:
                self._next_eviction_check = 0.0
                self.check_evictions(now)
                self.bus.undeclare()
            self.recorder.close()
            if self.ingress is not None:
                self.ingress.close()
            if self.session is not None:
                close_session(self.session)
            log.info(
                "swarmd %s stopped after %d ticks (%d overruns, %d rejected, %d evicted)",
                self.config.agent,
                self.timer.ticks,
                self.timer.overruns,
                self.rejected_total,
                self.evicted_total,
            )
        return 0

    def _loop(self) -> None:
        period = self.timer.period
        origin = time.monotonic()
        slot = 0
        while not self.stop_requested.is_set():
            start = time.monotonic()
            self.timer.lateness.append(start - (origin + slot * period))
            self.tick(start)
            end = time.monotonic()
            self.timer.ticks += 1
            self.timer.last_work_s = end - start
            slot, late = next_slot(origin, period, slot, end)
            if late:  # missed the next slot: tick at once (`swarmd.loop_schedule`)
                self.timer.overruns += 1
            self._wait_until(origin + slot * period)

    def _wait_until(self, deadline: float) -> None:
        """Sleep to the next tick, waking to take events and commands the moment they land."""
        while not self.stop_requested.is_set():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return
            bus = self.bus
            if bus is None:
                self.stop_requested.wait(remaining)
                return
            if not bus.wake.wait(remaining):
                return
            bus.wake.clear()
            self.take_urgent(bus, deadline)

    def take_urgent(self, bus: SwarmBus, deadline: float) -> None:
        """Take events and commands between ticks, within a budget that ends well before the
        next tick, so a flood of them never makes the tick late."""
        now = time.monotonic()
        budget_end = min(now + DRAIN_BUDGET * self.timer.period, deadline - URGENT_SLACK_S)
        # The batch's puts (its state with the new phi and books) leave once its records are
        # durable: a state reports only what the store holds. The loop syncs and sends them
        # itself (a thread's turn costs ms on a busy machine), unless the writer is syncing.
        with bus.batch(inline=True):
            for inbox in (bus.event_inbox, bus.cmd_inbox):
                for inbound in bus.drain(inbox, DRAIN_BATCH):
                    self.take(inbound, now)
                    if time.monotonic() >= budget_end:
                        break
            for inbound in bus.replies.take(DRAIN_BATCH if time.monotonic() < budget_end else 0):
                self.take(inbound, now, "reply")  # a fetch's answers: a catch-up
            if bus.event_inbox.queue or bus.cmd_inbox.queue or bus.replies.replies:
                bus.wake.set()  # more than one batch: come back after a look at the clock
            self.sync(deadline - URGENT_SLACK_S - time.monotonic())

    def sync(self, budget: float) -> None:
        """One fsync of what was admitted, here unless the writer is busy or a sync as slow as
        the last would take over `budget` s (a slow disk never stalls the loop)."""
        if self.store.pending and not self.writer.busy() and self.store.last_sync_s < budget:
            self.store.flush(time.monotonic())
        elif self.store.pending:
            self.writer.request()

    def install_signal_handlers(self) -> None:
        def handler(signum: int, frame: FrameType | None) -> None:
            log.info("signal %d: shutting down", signum)
            self.stop_requested.set()
            if self.bus is not None:
                self.bus.wake.set()

        signal.signal(signal.SIGTERM, handler)
        signal.signal(signal.SIGINT, handler)
