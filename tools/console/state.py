"""The console's own view of a swarm: one Zenoh session, aggregated, thread-safe.

`SwarmView` joins the swarm like `swarmctl` does (`tools.ops.client.swarm_session`) and keeps what
an operator's screen needs: each agent's latest state, trail and c_k, the events and operator
commands (the winning revision of each, as every replica picks it), and the liveliness tokens.

Threads. Zenoh delivers into `RingChannel`s, so no Python code of ours runs on Zenoh's threads;
the view's own loop thread drains them, rebuilds the JSON the page reads (`state_json`,
`book_json`, `coverage_json`, `targets_json`, each with a version number) and computes the
heat maps with numpy. A second thread re-asks the agents for their events and commands now
and then (a late joiner's catch-up, as the daemons do). HTTP threads only read prebuilt
bytes under the lock, or call `preview`, which composes a target from a copy of the current
inputs.

The JSON of each item and the heat-map encoding are in `tools.console.render`.
"""

from __future__ import annotations

import collections
import contextlib
import json
import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import zenoh

from agents.basis import CosineBasis, FloatArray
from agents.roles import DEFAULT_ROLES, Role
from agents.stats import combine
from protocol import codec, keys
from protocol.models import AgentState, CkUpdate, Event, OperatorCommand, Zone
from protocol.signed import unwrap
from swarmd.zones import zone_polygons
from tools.console.render import (
    agent_json,
    command_json,
    encode_grid,
    event_json,
    points_json,
    rounded,
    target_grid,
)
from tools.ops.client import (
    ClientSettings,
    fetch_commands,
    fetch_events,
    fetch_zones,
    swarm_session,
)

log = logging.getLogger("swarmctl.console")

AGENT_COLORS = (
    "#ff4fa3",
    "#ff9f1a",
    "#40c4ff",
    "#c77dff",
    "#ffe14d",
    "#7cf29c",
    "#ff6e6e",
    "#f8f9fa",
)
"""Agent colours, in order of first appearance; none of them occurs in the heat colour map."""

OPERATOR_COLORS = ("#22d3ee", "#f472b6", "#a3e635", "#fb923c", "#818cf8", "#facc15")

TICK_S = 0.2
"""How often the agents' positions are republished to the page."""
HEAT_S = 1.0
"""How often the coverage heat map is recomputed."""
SYNC_S = 10.0
"""How often the events and commands are re-fetched from the agents."""
FORGET_S = 120.0
"""An agent neither alive nor heard for this long leaves the view."""
CK_TIMEOUT_S = 3.0
"""c_k older than this no longer counts in the swarm's coverage (the daemons' peer timeout)."""
TRAIL_POINTS = 600
TRAIL_STEP = 0.004
"""A trail point is added when the agent moved this far (units) or every 2 s."""
COVERAGE_RESOLUTION = 50


@dataclass
class _Track:
    name: str
    color: str
    state: AgentState | None = None
    received: float = -math.inf
    alive: bool = False
    alive_changed: float = field(default_factory=time.monotonic)
    ck: CkUpdate | None = None
    ck_received: float = -math.inf
    trail: collections.deque[tuple[float, float, float]] = field(
        default_factory=lambda: collections.deque(maxlen=TRAIL_POINTS)
    )
    """(x, y, monotonic time it was added) per point."""
    trail_time: float = -math.inf


class SwarmView:
    """What the console knows about one swarm; start() joins it, close() leaves."""

    def __init__(
        self,
        settings: ClientSettings,
        roles: Mapping[str, Role] | None = None,
        tick_s: float = TICK_S,
    ) -> None:
        self.settings = settings
        self.roles: dict[str, Role] = dict(roles or DEFAULT_ROLES)
        self.basis = CosineBasis(10, settings.workspace.lengths)
        self.tick_s = tick_s
        self.session: zenoh.Session | None = None
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._stop = threading.Event()
        self._stack = contextlib.ExitStack()
        self._threads: list[threading.Thread] = []
        self._subscribers: dict[str, Any] = {}
        self._agents: dict[str, _Track] = {}
        self._events: dict[str, Event] = {}
        self._commands: dict[str, OperatorCommand] = {}
        self._zones: dict[str, Zone] = {}
        self._operator_colors: dict[str, str] = {}
        self._rejected = 0
        self._viewers = 0
        self._zenoh_peers = 0
        self._zenoh_routers = 0
        self._book_version = 1
        self._state_version = 0
        self._coverage_version = 0
        self._targets_version = 0
        self._state_bytes = b"{}"
        self._book_bytes = b"{}"
        self._coverage_bytes = b'{"version":0,"grid":null}'
        self._targets_bytes = b'{"version":0,"roles":{}}'
        self._started = time.monotonic()

    # -- lifecycle ------------------------------------------------------------------------------

    def start(self) -> None:
        session = self._stack.enter_context(swarm_session(self.settings))
        self.session = session
        swarm = self.settings.swarm
        ring = zenoh.handlers.RingChannel
        try:
            self._subscribers = {
                "state": session.declare_subscriber(keys.all_state(swarm), ring(4096)),
                "ck": session.declare_subscriber(keys.all_ck(swarm), ring(1024)),
                "event": session.declare_subscriber(keys.all_events(swarm), ring(1024)),
                "cmd": session.declare_subscriber(keys.all_commands(swarm), ring(256)),
                "zone": session.declare_subscriber(keys.all_zones(swarm), ring(256)),
                "alive": session.liveliness().declare_subscriber(
                    keys.all_alive(swarm), ring(1024), history=True
                ),
            }
        except BaseException:
            self.close()
            raise
        self._build_book()
        for name, target in (("console-view", self._loop), ("console-sync", self._sync)):
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)

    def close(self) -> None:
        self._stop.set()
        with self._changed:
            self._changed.notify_all()
        for thread in self._threads:
            thread.join(timeout=5.0)
        for subscriber in self._subscribers.values():
            with contextlib.suppress(Exception):  # a closing session may refuse; go on
                subscriber.undeclare()
        self._subscribers = {}
        self._stack.close()
        self.session = None

    @property
    def stopping(self) -> bool:
        return self._stop.is_set()

    # -- reading (any thread) -------------------------------------------------------------------

    def state_json(self) -> tuple[int, bytes]:
        with self._lock:
            return self._state_version, self._state_bytes

    def book_json(self) -> tuple[int, bytes]:
        with self._lock:
            return self._book_version, self._book_bytes

    def coverage_json(self) -> tuple[int, bytes]:
        """The swarm's time-averaged coverage (c_k reconstruction), renewed every HEAT_S."""
        with self._lock:
            return self._coverage_version, self._coverage_bytes

    def targets_json(self) -> tuple[int, bytes]:
        """Each role's target density; its version is the book version it was composed from."""
        with self._lock:
            return self._targets_version, self._targets_bytes

    def wait_state(self, after: int, timeout: float) -> int:
        """Block until the state version passes `after` (or timeout); return the version."""
        with self._changed:
            self._changed.wait_for(
                lambda: self._state_version > after or self._stop.is_set(), timeout
            )
            return self._state_version

    def trails(self) -> dict[str, list[list[float]]]:
        """agent -> [x, y, age in s] per point, oldest first (the page fades them by age)."""
        now = time.monotonic()
        with self._lock:
            return {
                name: [[rounded(x), rounded(y), round(now - t, 1)] for x, y, t in track.trail]
                for name, track in self._agents.items()
            }

    def snapshot(self) -> dict[str, Any]:
        """Everything at once (the page's first load, and tests): state, book, heat, trails."""
        trails = self.trails()
        with self._lock:
            blobs = (self._state_bytes, self._book_bytes, self._coverage_bytes, self._targets_bytes)
        state, book, coverage, targets = (json.loads(b) for b in blobs)
        return {
            "state": state,
            "book": book,
            "coverage": coverage,
            "targets": targets,
            "trails": trails,
        }

    def live_agents(self) -> list[str]:
        with self._lock:
            return sorted(name for name, track in self._agents.items() if track.alive)

    def events(self) -> dict[str, Event]:
        with self._lock:
            return dict(self._events)

    def commands(self) -> dict[str, OperatorCommand]:
        with self._lock:
            return dict(self._commands)

    def viewer(self, delta: int) -> None:
        with self._lock:
            self._viewers = max(0, self._viewers + delta)

    # -- what the console itself sends ----------------------------------------------------------

    def offer_event(self, event: Event) -> None:
        """Take an event the console published (its own subscriber hears it too)."""
        with self._lock:
            self._merge_event(event)

    def offer_command(self, command: OperatorCommand) -> None:
        with self._lock:
            self._merge_command(command)

    def next_revision(self, operator: str) -> int:
        """The revision the operator's next command must carry: above every replica's."""
        known = self.commands().get(operator)
        latest = known.revision if known is not None else -1
        if self.session is not None:
            fetched = fetch_commands(self.session, self.settings.swarm, timeout=1.0).get(operator)
            if fetched is not None:
                latest = max(latest, fetched.revision)
                self.offer_command(fetched)
        return latest + 1

    def preview(self, role: str, own: OperatorCommand | None) -> dict[str, Any]:
        """The target of `role` if the console's operator's command were `own` (None: cleared)."""
        if role not in self.roles:
            raise ValueError(f"unknown role {role!r}; known: {', '.join(sorted(self.roles))}")
        with self._lock:
            events = list(self._events.values())
            commands = [c for op, c in self._commands.items() if op != self.settings.operator]
            zones = self._zone_polygons()
        if own is not None:
            commands.append(own)
        grid = target_grid(self.basis, self.roles[role], events, commands, zones=zones)
        return encode_grid(grid)

    # -- the loop -------------------------------------------------------------------------------

    def _loop(self) -> None:
        next_tick = next_heat = next_links = 0.0
        while not self._stop.is_set():
            try:
                self._drain()
                now = time.monotonic()
                if now >= next_links:
                    self._count_links()
                    next_links = now + 1.0
                if now >= next_heat:
                    self._compute_heat()
                    next_heat = now + HEAT_S
                if now >= next_tick:
                    self._build_state()
                    next_tick = now + self.tick_s
            except Exception:  # the view must outlive any one bad sample or computation
                log.exception("console view loop")
            self._stop.wait(0.05)

    def _sync(self) -> None:
        while not self._stop.is_set():
            session = self.session
            if session is None:
                return
            try:
                events = fetch_events(session, self.settings.swarm, timeout=2.0)
                commands = fetch_commands(session, self.settings.swarm, timeout=2.0)
                zones = fetch_zones(session, self.settings.swarm, timeout=2.0)
                with self._lock:
                    for zone in zones.values():
                        self._merge_zone(zone)
                    for event in events.values():
                        self._merge_event(event)
                    for command in commands.values():
                        self._merge_command(command)
            except Exception as err:  # e.g. the session closing under us
                if not self._stop.is_set():
                    log.warning("console sync: %s", err)
            self._stop.wait(SYNC_S)

    def _samples(self, name: str, limit: int) -> list[Any]:
        subscriber = self._subscribers.get(name)
        out: list[Any] = []
        if subscriber is None:
            return out
        for _ in range(limit):
            sample = subscriber.try_recv()
            if sample is None:
                break
            out.append(sample)
        return out

    def _drain(self) -> None:
        swarm = self.settings.swarm
        now = time.monotonic()
        decoded: list[tuple[str, str, Any]] = []
        for kind, model in (
            ("state", AgentState),
            ("ck", CkUpdate),
            ("event", Event),
            ("cmd", OperatorCommand),
            ("zone", Zone),
        ):
            for sample in self._samples(kind, 4096):
                if sample.kind == zenoh.SampleKind.DELETE:
                    continue
                try:
                    parsed = keys.parse_key(str(sample.key_expr), swarm)
                    message = codec.decode(unwrap(sample.payload.to_bytes()), model)
                except (ValueError, codec.DecodeError):
                    self._rejected += 1
                    continue
                decoded.append((kind, parsed.name, message))
        alive: list[tuple[str, bool]] = []
        for sample in self._samples("alive", 1024):
            try:
                parsed = keys.parse_key(str(sample.key_expr), swarm)
            except ValueError:
                continue
            alive.append((parsed.name, sample.kind != zenoh.SampleKind.DELETE))
        with self._lock:
            for name, is_alive in alive:
                track = self._track(name)
                if track.alive != is_alive:
                    track.alive = is_alive
                    track.alive_changed = now
            for kind, name, message in decoded:
                if kind == "state" and message.agent == name:
                    self._take_state(message, now)
                elif kind == "ck" and message.agent == name:
                    track = self._track(name)
                    track.ck, track.ck_received = message, now
                elif kind == "event" and message.id == name:
                    self._merge_event(message)
                elif kind == "cmd" and message.operator == name:
                    self._merge_command(message)
                elif kind == "zone" and message.id == name:
                    self._merge_zone(message)
                else:
                    self._rejected += 1  # a message on someone else's key
            for name in [
                n
                for n, t in self._agents.items()
                if not t.alive and now - max(t.received, t.alive_changed) > FORGET_S
            ]:
                del self._agents[name]

    def _track(self, name: str) -> _Track:
        track = self._agents.get(name)
        if track is None:
            used = {t.color for t in self._agents.values()}
            free = [c for c in AGENT_COLORS if c not in used]
            color = free[0] if free else AGENT_COLORS[len(self._agents) % len(AGENT_COLORS)]
            track = self._agents[name] = _Track(name, color)
        return track

    def _take_state(self, state: AgentState, now: float) -> None:
        track = self._track(state.agent)
        if track.state is not None and state.seq < track.state.seq and now - track.received < 5:
            return  # a reordered, older state
        track.state, track.received = state, now
        x, y = state.position
        last = track.trail[-1] if track.trail else None
        if (
            last is None
            or math.hypot(x - last[0], y - last[1]) >= TRAIL_STEP
            or now - track.trail_time >= 2.0
        ):
            track.trail.append((x, y, now))
            track.trail_time = now

    def _merge_event(self, event: Event) -> None:
        if not self.settings.workspace.contains(event.position, margin=1e-9):
            self._rejected += 1
            return
        current = self._events.get(event.id)
        if current is None or event.supersedes(current):
            self._events[event.id] = event
            self._book_changed()

    def _merge_command(self, command: OperatorCommand) -> None:
        current = self._commands.get(command.operator)
        if current is None or command.supersedes(current):
            self._commands[command.operator] = command
            self._book_changed()

    def _merge_zone(self, zone: Zone) -> None:
        if not all(self.settings.workspace.contains(p, margin=1e-9) for p in zone.polygon):
            self._rejected += 1
            return
        current = self._zones.get(zone.id)
        if current is None or zone.supersedes(current):
            self._zones[zone.id] = zone
            self._book_changed()

    def _zone_polygons(self) -> tuple[FloatArray, ...]:
        """The active operator zones, as the robots add them to phi (their config's own
        zones are not on the bus, so the console cannot show those)."""
        return zone_polygons((), self._zones.values())

    def _operator_color(self, operator: str) -> str:
        color = self._operator_colors.get(operator)
        if color is None:
            index = len(self._operator_colors) % len(OPERATOR_COLORS)
            color = self._operator_colors[operator] = OPERATOR_COLORS[index]
        return color

    def _book_changed(self) -> None:
        self._book_version += 1
        self._build_book()

    def _build_book(self) -> None:
        """Events and commands as JSON (called with the lock held; both are small)."""
        commands = []
        for operator in sorted(self._commands):
            command = self._commands[operator]
            mine = operator == self.settings.operator
            commands.append(command_json(operator, command, mine, self._operator_color(operator)))
        book = {
            "version": self._book_version,
            "events": [event_json(self._events[k]) for k in sorted(self._events)],
            "commands": commands,
            "zones": [
                {
                    "id": z.id,
                    "operator": z.operator,
                    "revision": z.revision,
                    "polygon": points_json(z.polygon),
                }
                for _, z in sorted(self._zones.items())
                if z.status == "active"
            ],
        }
        self._book_bytes = json.dumps(book, separators=(",", ":")).encode()

    def _count_links(self) -> None:
        session = self.session
        if session is None:
            return
        peers = len(list(session.info.peers_zid()))
        routers = len(list(session.info.routers_zid()))
        with self._lock:
            self._zenoh_peers, self._zenoh_routers = peers, routers

    def _build_state(self) -> None:
        now = time.monotonic()
        wall = time.time()
        with self._lock:
            agents = []
            for name in sorted(self._agents):
                track = self._agents[name]
                age = now - track.received
                agents.append(agent_json(name, track.color, track.alive, track.state, age))
            fresh = [a for a in agents if a.get("health") in ("ok", "warn") and "metric" in a]
            operators = [
                {"name": op, "active": c.action == "set", "color": self._operator_color(op)}
                for op, c in sorted(self._commands.items())
            ]
            self._state_version += 1
            state_json = {
                "version": self._state_version,
                "time": wall,
                "swarm": self.settings.swarm,
                "agents": agents,
                "metric": (sum(a["metric"] for a in fresh) / len(fresh)) if fresh else None,
                "book_version": self._book_version,
                "coverage_version": self._coverage_version,
                "targets_version": self._targets_version,
                "connected": {
                    "agents_alive": sorted(n for n, t in self._agents.items() if t.alive),
                    "zenoh_peers": self._zenoh_peers,
                    "zenoh_routers": self._zenoh_routers,
                    "viewers": self._viewers,
                    "operators": operators,
                    "rejected": self._rejected,
                    "uptime_s": round(now - self._started, 1),
                },
            }
            self._state_bytes = json.dumps(state_json, separators=(",", ":")).encode()
            self._changed.notify_all()

    def _compute_heat(self) -> None:
        now = time.monotonic()
        with self._lock:
            parts = [
                (t.ck.as_array(), t.ck.weight)
                for t in self._agents.values()
                if t.ck is not None and now - t.ck_received <= CK_TIMEOUT_S
            ]
            book = self._book_version
            stale_targets = book != self._targets_version
            events = list(self._events.values())
            commands = list(self._commands.values())
            zones = self._zone_polygons()
        coverage: dict[str, Any] = {"grid": None, "agents": 0, "weight_s": 0.0}
        if parts:
            k = parts[0][0].shape[0]
            parts = [p for p in parts if p[0].shape == (k, k)]
            ck, weight = combine(parts)
            basis = self.basis if self.basis.k == k else CosineBasis(k, self.basis.lengths)
            coverage = {
                "grid": encode_grid(basis.reconstruct(ck, COVERAGE_RESOLUTION)),
                "agents": len(parts),
                "k": k,
                "weight_s": rounded(weight, 1),
            }
        targets: dict[str, Any] = {}
        if stale_targets:
            for name, role in self.roles.items():
                try:
                    grid = target_grid(self.basis, role, events, commands, zones=zones)
                    targets[name] = encode_grid(grid)
                except ValueError as err:
                    log.warning("cannot compose the %s target: %s", name, err)
        with self._lock:
            self._coverage_version += 1
            coverage["version"] = self._coverage_version
            self._coverage_bytes = json.dumps(coverage, separators=(",", ":")).encode()
            if stale_targets:
                self._targets_version = book
                body = {"version": book, "roles": targets}
                self._targets_bytes = json.dumps(body, separators=(",", ":")).encode()
