"""The daemon's sans-I/O core, in h11's shape: raw inputs in, effects out.

`AgentCore` is what one robot thinks. It owns no socket, no clock and no thread. The shell
(`swarmd.daemon` over Zenoh, `tools.sim.inprocess` in-process, replay from a log) hands it every
input exactly as it arrived (`swarmd.inputs`: bytes with their key, liveliness changes,
ticks) and carries out the effects it returns (`swarmd.effects`), nothing else. The core
alone admits a message (`swarmd.admission`), so the simulator and replay run the robots'
exact checks; the same inputs in the same order give bit-identical effects.

The rules `feed` keeps:

* It is total: no input, however malformed, raises out of it.
* An input that is not applied leaves the state exactly as it was, and yields one
  `Rejected` with a stable reason code.
* The target phi is recomposed at most once between two ticks: the first event or command
  after a tick acts at once (a DD is avoided a tick sooner), later ones wait for the tick,
  so a flood of valid events cannot stall the loop.
* Pushes are rate limited per origin (`swarmd.rate_limits`): an event, command or control
  request past its origin's bucket is rejected as ``<kind>:rate_limited`` and changes
  nothing; replies to our own fetches and local inputs are not limited, so anything one
  robot stored still reaches every robot.
* Anti-entropy (`Fetch`) is asked for when a peer (re)appears, when a peer counts again
  after an outage, and every `sync_period` seconds.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import ClassVar, assert_never

import numpy as np

from agents.basis import CosineBasis, FloatArray
from agents.composition import TargetComposer
from agents.stats import TimeAverage
from agents.swarm_sum import SwarmSum
from protocol import keys, limits
from protocol.models import (
    AgentState,
    CkUpdate,
    Event,
    OperatorCommand,
    Zone,
)
from swarmd.admission import (
    AdmissionContext,
    Admitted,
    BooksQuery,
    CkIn,
    CommandIn,
    ControlIn,
    EventIn,
    StateIn,
    ZoneIn,
    admit,
    admit_link,
    held_key,
    untimely,
)
from swarmd.books import (
    CommandBook,
    DigestKeeper,
    EventBook,
    Outcome,
    event_spec,
    region_seed,
    region_specs,
    target_from_books,
)
from swarmd.control_step import ControlStep, TickOutput, make_controller
from swarmd.effects import (
    Control,
    Drive,
    Effect,
    Log,
    Persist,
    Publish,
    Rejected,
    Relay,
    Reply,
)
from swarmd.gossip import RESYNC_DEBOUNCE_S, Gossip
from swarmd.inputs import CoreInput, LinkChange, Received, Tick
from swarmd.local_planning import LocalPlanning
from swarmd.loop_schedule import RECOMPOSE_SPACING
from swarmd.peers import PeerTable
from swarmd.rate_limits import OriginLimiter, RateLimit
from swarmd.settings import CoreSettings
from swarmd.signing import Verifier
from swarmd.vehicle.base import VehicleCommand
from swarmd.zones import ZoneBook, dd_keep_outs, over_budget, target_phik, zone_polygons

# Re-announcements of newly learned events and commands per tick, at most: under a flood
# the rest reach the others through their digests.
RELAYS_PER_TICK = 16


def coefficient_bound(basis: CosineBasis) -> float:
    """The largest |c_k| any real trajectory can have (`protocol.limits.max_coefficient`),
    plus float32 rounding. A peer's c_k beyond it is not a time average of anything."""
    return limits.max_coefficient(basis.lengths) * (1 + 1e-6)


max_statistics_weight = limits.max_statistics_weight


class AgentCore(Gossip, ControlStep):
    """One robot's mind. `feed` is its only door; read-only views serve tools and tests."""

    snapshot_exclude: ClassVar[tuple[str, ...]] = ("last_output", "_admission", "_composer")
    """Attributes that are outputs, not state: a snapshot leaves them out."""

    def __init__(
        self,
        settings: CoreSettings,
        events: Iterable[Event] = (),
        commands: Iterable[OperatorCommand] = (),
        zones: Iterable[Zone] = (),
    ) -> None:
        self.settings = settings
        self.basis = CosineBasis(settings.k, settings.workspace.lengths)
        self._events = EventBook(events)
        self._commands = CommandBook(commands)
        self._zones = ZoneBook(zones)
        self.zones_revision = 0
        """Advances whenever the set of active no-go zones changes: a shell that keeps
        fences on the autopilot re-reads `no_go_zones` then."""
        self._zone_polygons: tuple[int, tuple[FloatArray, ...]] | None = None
        self._keep_out_discs: FloatArray | None = None  # None: rebuild
        self.peers = PeerTable(
            settings.agent,
            settings.peer_timeout,
            settings.k,
            settings.use_liveliness,
            coefficient_bound=coefficient_bound(self.basis),
            max_weight=max_statistics_weight(settings.memory),
        )
        self.stats = TimeAverage(self.basis, settings.memory)
        # The peers' statistics as a running sum with their predicted samples (O(K^2) a tick).
        self.swarm_sum = SwarmSum(
            self.basis, settings.dt, settings.memory, lookahead=max(settings.plan_points, 4)
        )
        self._tick_index = 0
        self._tick_origin: float | None = None
        # Where the agent is and its controller's plan, for the intended path sent with c_k.
        self._plan: tuple[tuple[float, float], FloatArray] | None = None
        # The local planner between the controller and the vehicle, with the peers' motion.
        self.planning = LocalPlanning(settings)
        self.controller = make_controller(
            settings.controller,
            self.basis,
            settings.dynamics,
            settings.dt,
            settings.controller_options,
        )
        verifier = (
            Verifier(settings.trust_anchor.encode()) if settings.trust_anchor is not None else None
        )
        self._admission = AdmissionContext(
            settings.swarm, settings.agent, settings.workspace.lengths, verifier
        )
        # Pushes per origin (events) and per operator (commands, control): `swarmd.rate_limits`.
        self._event_limiter = OriginLimiter(RateLimit(settings.event_rate_hz, settings.event_burst))
        self._command_limiter = OriginLimiter(
            RateLimit(settings.command_rate_hz, settings.command_burst)
        )
        self._control_limiter = OriginLimiter(
            RateLimit(settings.control_rate_hz, settings.control_burst)
        )
        self._wire: dict[tuple[str, str], bytes] = {}
        """The bytes each event ("event", id), command ("cmd", operator) and zone ("zone",
        id) came in, to serve and relay them unchanged, signatures included."""
        self._ck_key = keys.ck_key(settings.swarm, settings.agent)
        self._state_key = keys.state_key(settings.swarm, settings.agent)
        self._control_key = keys.control_key(settings.swarm, settings.agent)
        # Until the books compose (at the first tick), and if they ever fail to, fly the
        # uniform target: an isolated agent with no task still covers the whole field.
        self.phik: FloatArray = target_from_books(settings.role, (), ()).coefficients(self.basis)
        # phi_k kept up to date per event (O(K^2) to compose, whatever the number of events);
        # rebuilt from the books on restore, exactly (its sums do not depend on order).
        self._composer = TargetComposer(self.basis, settings.role)
        for event in self._events.all():
            self._compose_event(event)
        for command in self._commands.latest():
            self._compose_command(command)
        self.phi_revision = 0
        self._phi_dirty = True
        self._phi_changed_since_tick = False
        self._recomposed_since_tick = False
        self._last_recompose = -math.inf
        self.last_state: AgentState | None = None
        self._seq = 0
        self._state_seq = 0
        self._last_tick: float | None = None
        self._last_fresh: float | None = None
        self._last_ck_publish = -math.inf
        self._last_state_publish = -math.inf
        self._wall_offset = settings.clock_offset
        # Message times are checked against the wall clock once the core knows it: the
        # daemon gives it at start, a core driven by hand learns it at its first tick.
        self._wall_known = settings.clock_offset != 0.0
        self._counted: tuple[str, ...] = ()
        self._next_sync: float | None = None
        self._resync_at: float | None = None
        self._last_fetch = -math.inf
        self._digest = DigestKeeper()
        for event in self._events.all():
            self._digest.put(event)
        for command in self._commands.latest():
            self._digest.put(command)
        for zone in self._zones.all():
            self._digest.put(zone)
        self._differs_since: dict[str, float] = {}
        self._relays_since_tick = 0
        self._answers_served = 0
        self.last_metric = math.nan
        self.last_output: TickOutput | None = None
        """What the last tick decided (its command, c_k, state); for recorders and tests."""

    # -- read-only views ------------------------------------------------------------------

    @property
    def events(self) -> EventBook:
        """The events this agent knows (read it, never offer to it: feed the core)."""
        return self._events

    @property
    def commands(self) -> CommandBook:
        return self._commands

    @property
    def zones(self) -> ZoneBook:
        """The operators' no-go zones this agent knows, cleared ones included."""
        return self._zones

    def no_go_zones(self) -> tuple[FloatArray, ...]:
        """Where this robot must never go: the config's polygons (`CoreSettings.no_go_zones`)
        then the operators' active zones by id, each a (V, 2) float array in workspace
        units. The target is zero inside them; planner and fences keep the robot out."""
        # Rebuilt only when the active zones change (`zones_revision`): the planner asks
        # every tick. The arrays are shared between calls: callers must not write to them.
        cached = self._zone_polygons
        if cached is None or cached[0] != self.zones_revision:
            polygons = zone_polygons(self.settings.no_go_zones, self._zones.active())
            for polygon in polygons:
                polygon.flags.writeable = False
            cached = self._zone_polygons = (self.zones_revision, polygons)
        return cached[1]

    def planner_discs(self) -> FloatArray:
        """The discs the local planner keeps out of, (D, 3) rows of (centre x, centre y,
        radius) in workspace units: the active DDs' keep-outs (`swarmd.zones.dd_keep_outs`,
        `CoreSettings.dd_keep_out_sigmas`). Read-only, shared between calls."""
        discs = self._keep_out_discs
        if discs is None:
            discs = self._keep_out_discs = dd_keep_outs(
                self._events.active(),
                self.settings.dd_keep_out_sigmas,
                self.settings.workspace.lengths,
            )
        return discs

    @property
    def state(self) -> AgentState | None:
        """The state of the last tick (published or not)."""
        return self.last_state

    # -- the one entry point ----------------------------------------------------------------

    def feed(self, item: CoreInput) -> list[Effect]:
        """Apply one input and return what the shell must do, in order. Never raises."""
        try:
            match item:
                case Received():
                    return self._received(item)
                case LinkChange():
                    return self._link_change(item)
                case Tick():
                    return self._tick(item)
                case _:
                    assert_never(item)
        except Exception as err:  # total: a bug must cost one input, never the robot
            detail = f"{type(item).__name__}: {type(err).__name__}: {err}"[:300]
            effects: list[Effect] = [Rejected(f"internal:{type(err).__name__}", detail)]
            if isinstance(item, Tick):
                effects.append(Drive(VehicleCommand(stop=True)))
            return effects

    # -- received bytes -------------------------------------------------------------------

    def _received(self, item: Received) -> list[Effect]:
        if item.via != "query" and self._already_held(item.key, item.payload):
            # The very bytes we hold for that key (a relay, a fetch answered again): a
            # duplicate, which changes nothing; found without decoding or verifying it.
            return []
        admitted = admit(item, self._admission, item.now + self._wall_offset)
        if isinstance(admitted, Rejected):
            if item.via == "query" and item.key == self._control_key:
                return [admitted, Reply(self._control_key, f"error: {admitted.detail}".encode())]
            return [admitted]
        untimely = self._untimely(admitted, item.now)
        if untimely is not None:
            if isinstance(admitted, ControlIn):
                return [untimely, Reply(self._control_key, f"error: {untimely.detail}".encode())]
            return [untimely]
        match admitted:
            case CkIn(message):
                return self._take_ck(message, item.now)
            case StateIn(message):
                self.peers.note_state(message.agent, message.role, message.position, item.now)
                self.planning.motion.note_state(
                    message.agent,
                    message.position,
                    message.heading,
                    message.speed,
                    item.now,
                    self._sent_age(message.time, item.now),
                )
                self._compare_digest(message.agent, message.digest, item.now)
                return []
            case EventIn(message, key, payload, relay):
                # `relay`: it came from this robot or a fetch, never rate limited.
                effects = self._take_event(message, payload, item.now, pushed=not relay)
                return self._relayed(effects, key, payload) if relay else effects
            case CommandIn(message, key, payload, relay):
                effects = self._take_command(message, payload, item.now, pushed=not relay)
                return self._relayed(effects, key, payload) if relay else effects
            case ZoneIn(message, key, payload, relay):
                effects = self._take_zone(message, payload, item.now, pushed=not relay)
                return self._relayed(effects, key, payload) if relay else effects
            case ControlIn(request):
                if not self._control_limiter.take(request.operator, item.now):
                    detail = f"operator {request.operator} sends control requests too fast"
                    return [
                        Rejected("ctl:rate_limited", detail),
                        Reply(self._control_key, f"error: {detail}".encode()),
                    ]
                answer = "ok: resume requested" if request.action == "resume" else "ok: holding"
                return [
                    Log("warning", f"operator {request.operator} asks to {request.action}"),
                    Control(request.action, request.operator),
                    Reply(self._control_key, answer.encode()),
                ]
            case BooksQuery(what):
                return self._answer(what)
            case _:
                assert_never(admitted)

    def _already_held(self, key: str, payload: bytes) -> bool:
        settings = self.settings
        held = held_key(key, payload, settings.swarm, settings.agent)
        return held is not None and self._wire.get(held[0]) == held[1]

    def _untimely(self, admitted: Admitted, now: float) -> Rejected | None:
        """Outside the window around our wall clock (`admission.untimely`), once known."""
        return untimely(admitted, now + self._wall_offset) if self._wall_known else None

    def _relayed(self, effects: list[Effect], key: str, payload: bytes) -> list[Effect]:
        """Re-announce, once, what this robot learned first-hand (from itself or a fetch):
        a put from its originator already reached whoever the originator reaches, and the
        digests in every state carry anything further, so relays cost no N^2 storm."""
        learned = any(isinstance(e, Persist) for e in effects)
        if learned and self._relays_since_tick < RELAYS_PER_TICK:
            self._relays_since_tick += 1
            effects.insert(1, Relay(key, payload))
        return effects

    def _take_ck(self, message: CkUpdate, now: float) -> list[Effect]:
        if message.k != self.settings.k:
            return [Rejected("ck:k_mismatch", f"{message.agent}: k={message.k}")]
        coefficients = message.as_array()  # the table keeps it; the sum keeps none
        reason = self.peers.accept_ck(
            message.agent, message.seq, message.time, message.weight, coefficients, now
        )
        if reason is None:
            self._take_into_sum(message, now, coefficients)
        if reason is not None:
            return [Rejected(f"ck:{reason}", f"c_k from {message.agent} seq {message.seq}")]
        return []

    def _take_event(
        self, event: Event, wire: bytes, now: float, pushed: bool = False
    ) -> list[Effect]:
        if not self.settings.workspace.contains(event.position, margin=1e-9):
            return [Rejected("event:outside_workspace", f"{event.id} at {event.position}")]
        outcome = self._events.preview(event)
        if outcome is Outcome.DUPLICATE:
            return []
        if outcome is Outcome.STALE:
            previous = self._events.get(event.id)
            assert previous is not None
            return [
                Rejected(
                    "event:old_revision",
                    f"{event.id} rev {event.revision} is older than rev {previous.revision}",
                )
            ]
        if pushed and not self._event_limiter.take(event.origin, now):
            # Nothing stored changes; whoever stored it serves it to our next fetch.
            return [Rejected("event:rate_limited", f"{event.id} from {event.origin}")]
        self._events.offer(event)
        self._compose_event(event)
        self._digest.put(event)
        self._wire[("event", event.id)] = wire
        effects: list[Effect] = [
            Persist(event, wire),
            Log(
                "info",
                f"event {event.id} {outcome.value}: {event.kind} {event.status} at "
                f"({event.position[0]:.3f}, {event.position[1]:.3f}) rev {event.revision}",
            ),
        ]
        return effects + self._books_changed(now)

    def _take_command(
        self, command: OperatorCommand, wire: bytes, now: float, pushed: bool = False
    ) -> list[Effect]:
        outcome = self._commands.preview(command)
        if outcome is Outcome.DUPLICATE:
            return []
        if outcome is Outcome.STALE:
            return [
                Rejected("cmd:old_revision", f"{command.id} from {command.operator} is not newer")
            ]
        if pushed and not self._command_limiter.take(command.operator, now):
            return [Rejected("cmd:rate_limited", f"{command.id} from {command.operator}")]
        self._commands.offer(command)
        self._compose_command(command)
        self._digest.put(command)
        self._wire[("cmd", command.operator)] = wire
        effects: list[Effect] = [
            Persist(command, wire),
            Log(
                "info",
                f"command {command.id} from {command.operator}: {command.action} "
                f"({len(command.regions)} regions)",
            ),
        ]
        return effects + self._books_changed(now)

    def _sent_age(self, sent: float, now: float) -> float:
        """How long ago (s) a message stamped `sent` (its sender's wall clock) was sent, by
        our wall clock; 0 until the core knows its wall clock."""
        return now + self._wall_offset - sent if self._wall_known else 0.0

    def _take_zone(self, zone: Zone, wire: bytes, now: float, pushed: bool = False) -> list[Effect]:
        outside = [p for p in zone.polygon if not self.settings.workspace.contains(p, 1e-9)]
        if outside:
            return [Rejected("zone:outside_workspace", f"{zone.id} has a vertex at {outside[0]}")]
        outcome = self._zones.preview(zone)
        if outcome is Outcome.DUPLICATE:
            return []
        if outcome is Outcome.STALE:
            previous = self._zones.get(zone.id)
            assert previous is not None
            return [
                Rejected(
                    "zone:old_revision",
                    f"{zone.id} rev {zone.revision} is older than rev {previous.revision}",
                )
            ]
        too_many = over_budget(self.settings.no_go_zones, self._zones.active(), zone)
        if too_many is not None:
            return [Rejected("zone:too_many", f"{zone.id}: {too_many}")]
        if pushed and not self._command_limiter.take(zone.operator, now):
            # Zones are operators' orders like commands: the same bucket per operator.
            return [Rejected("zone:rate_limited", f"{zone.id} from {zone.operator}")]
        before = self._zones.get(zone.id)
        self._zones.offer(zone)
        self._digest.put(zone)
        self._wire[("zone", zone.id)] = wire
        effects: list[Effect] = [
            Persist(zone, wire),
            Log(
                "info",
                f"zone {zone.id} {outcome.value}: {zone.status}, {len(zone.polygon)} vertices, "
                f"from {zone.operator} rev {zone.revision}",
            ),
        ]
        was_active = before is not None and before.status == "active"
        if zone.status == "active" or was_active:
            self.zones_revision += 1
            return effects + self._books_changed(now)
        return effects  # a clear of a zone that was not active changes no target

    def _books_changed(self, now: float) -> list[Effect]:
        """Phi follows the books at once, but within `RECOMPOSE_SPACING` of the last at the
        next change or tick (with zones, a recompose is O(events): once per tick interval)."""
        self._phi_dirty = True
        self._differs_since.clear()
        spacing = math.inf if self.no_go_zones() else RECOMPOSE_SPACING * self.settings.dt
        if self._recomposed_since_tick and now - self._last_recompose < spacing:
            return []
        self._last_recompose = now
        effects = self._recompose()
        if self._phi_changed_since_tick and self.last_state is not None:
            state = self.state_between_ticks(now + self._wall_offset)
            if state is not None:
                effects.append(Publish(self._state_key, state))
        return effects

    def _link_change(self, item: LinkChange) -> list[Effect]:
        agent = admit_link(item.key, self._admission)
        if isinstance(agent, Rejected):
            return [agent]
        if agent is None:
            return []  # our own token, seen by our own liveliness subscriber
        reason = self.peers.alive(agent, item.alive, item.now)
        if reason is not None:
            return [Rejected(f"alive:{reason}", f"{item.key}")]
        effects: list[Effect] = [Log("info", f"peer {agent} {'joined' if item.alive else 'left'}")]
        if item.alive:
            # A peer (re)appeared: after a heal or a restart, both sides may miss events.
            self._resync_at = item.now + RESYNC_DEBOUNCE_S
        return effects

    # -- the target -----------------------------------------------------------------------

    def _compose_event(self, event: Event) -> None:
        """The composer follows the book: an active event counts, a cleared one no more."""
        self._composer.set_event(event.id, event_spec(event) if event.status == "active" else None)
        self._keep_out_discs = None  # the DDs' keep-outs follow the book too

    def _compose_command(self, command: OperatorCommand) -> None:
        regions = region_specs(command) if command.action == "set" else []
        self._composer.set_regions(command.operator, regions)

    def _recompose(self) -> list[Effect]:
        """Recompose phi from the books if they changed; on failure keep the last phi."""
        if not self._phi_dirty:
            return []
        self._phi_dirty = False
        self._recomposed_since_tick = True
        try:
            zones = self.no_go_zones()
            if zones:
                # Zero mass inside the no-go zones, on the target's own raster: O(events),
                # paid only while zones are in force (events are rate-limited per origin).
                target = target_from_books(
                    self.settings.role, self._events.active(), self._commands.active()
                )
                phik = target_phik(target, self.basis, zones)
            else:
                # Equal to target_from_books(...).coefficients(basis) up to rounding, in
                # O(K^2) whatever the number of events.
                phik = self._composer.coefficients()
            if not np.all(np.isfinite(phik)):
                raise ValueError("target coefficients are not finite")
        except (ValueError, ArithmeticError) as err:
            # Admission bounds every term so this should not happen; if it does, the robot
            # keeps flying the last good target rather than stopping.
            return [Rejected("target:compose_failed", str(err)[:300])]
        self.phik = phik
        self.phi_revision += 1
        self._phi_changed_since_tick = True
        return []

    def recompose(self) -> bool:
        """Recompose now if the books changed (used once at start-up); True if phi changed."""
        before = self.phi_revision
        self._recompose()
        return self.phi_revision != before

    # -- the tick ---------------------------------------------------------------------------

    def _tick(self, item: Tick) -> list[Effect]:
        effects: list[Effect] = []
        if self._phi_dirty:
            effects += self._recompose()
        self._wall_offset = item.wall_time - item.now
        self._wall_known = True
        output = self.tick(item.now, item.wall_time, item.vehicle, item.loop)
        self.last_output = output
        self._recomposed_since_tick = False
        self._relays_since_tick = 0
        effects.append(Drive(output.command))
        if output.ck is not None:
            effects.append(Publish(self._ck_key, output.ck))
        state_period = 1.0 / self.settings.state_publish_hz
        if item.now - self._last_state_publish >= state_period - 0.5 * self.settings.dt:
            effects.append(Publish(self._state_key, output.state))
            self._last_state_publish = item.now
        if output.phi_changed:
            effects.append(Log("info", f"phi revision {output.state.phi_revision}"))
        effects += self._sync_due(item.now, output.peers)
        return effects


__all__ = [
    "AgentCore",
    "CoreSettings",
    "TickOutput",
    "coefficient_bound",
    "event_spec",
    "make_controller",
    "max_statistics_weight",
    "region_seed",
    "region_specs",
]
