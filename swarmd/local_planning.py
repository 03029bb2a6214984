"""The core's local planning: what the peers shared about their motion, and the planner's call.

`PeerMotionBook` keeps, per peer, its last shared state (position, heading and speed, in
workspace units) and the intended path of its last c_k, stamped with the core's clock when
they arrived. `LocalPlanning.plan` turns the controller's control into one that keeps the
robot out of the no-go zones, inside the field and `min_separation_m` from every peer
(`agents.local_planner`). Pure: no I/O, no clock; `now` comes with every call. Physical
settings (metres) are converted to workspace units here, once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.basis import FloatArray
from agents.local_planner import (
    NO_DISCS,
    LocalPlan,
    PeerMotion,
    PlannerLimits,
    World,
    plan_motion,
)
from agents.planner_open import plan_in_the_open, zone_boxes
from agents.stall_clock import StallClock
from swarmd.settings import CoreSettings

PLANNED_MODELS = ("unicycle", "single_integrator")
"""Dynamics the planner searches controls for; others drive the controller's control."""

STALL_RADIUS_M = 0.25
"""A robot that stays within this distance (m) of where it was is stalled (turning in
place counts): the planner is told how long, and pushes it on. The bench's own measure of
a robot stationary (`tools.bench.ground.STATIONARY_M`): with 0.1 m a robot that inched
0.1 m in a corner restarted its count and the push never built up (seed 4 at 192.8 s,
seed 0 at 121 s); 0.5 m counted slow robots as stalled. notes/h-jam-round4.md."""


# Plain tuples, not objects: the recorder's snapshot writes and restores them as they are.
# A state: (position (2,), velocity (2,), received at); a path: ((P, 2) points, dt, received).
_Shared = tuple[tuple[float, float], tuple[float, float], float]
_SharedPath = tuple[FloatArray, float, float]


class PeerMotionBook:
    """The peers' last shared states and intended paths (workspace units, core clock).

    Entries older than `timeout` seconds are dropped; at most `max_peers` are kept (the
    newest win), so a flood of made-up ids costs bounded memory.
    """

    def __init__(self, own_agent: str, timeout: float, max_peers: int = 256) -> None:
        self.own_agent = own_agent
        self.timeout = timeout
        self.max_peers = max_peers
        self._states: dict[str, _Shared] = {}
        self._paths: dict[str, _SharedPath] = {}

    def note_state(
        self,
        agent: str,
        position: tuple[float, float],
        heading: float,
        speed: float,
        now: float,
        sent_age: float = 0.0,
    ) -> None:
        """A peer's shared state: position (units), heading (rad), speed (units/s), taken
        `sent_age` s before `now` (its own time stamp against ours: the network's delay and
        the wait for our tick; 0 when unknown)."""
        if agent == self.own_agent:
            return
        velocity = (speed * math.cos(heading), speed * math.sin(heading))
        at = now - self._age(sent_age)
        self._states[agent] = ((float(position[0]), float(position[1])), velocity, at)
        self._trim(self._states)

    def note_path(
        self, agent: str, path: FloatArray, dt: float, now: float, sent_age: float = 0.0
    ) -> None:
        """A peer's intended path (P, 2) units, one point every `dt` s from when it was sent
        (`sent_age` s before `now`)."""
        if agent == self.own_agent or len(path) < 2:
            return
        self._paths[agent] = (np.asarray(path, dtype=np.float64), dt, now - self._age(sent_age))
        self._trim(self._paths)

    def _age(self, sent_age: float) -> float:
        # A stamp from a skewed clock must neither make a state newer than its arrival nor
        # older than the timeout that drops it.
        return min(max(sent_age, 0.0), 0.5 * self.timeout) if math.isfinite(sent_age) else 0.0

    def _trim(self, table: dict[str, _Shared] | dict[str, _SharedPath]) -> None:
        if len(table) > self.max_peers:
            oldest = min(table, key=lambda a: (table[a][2], a))
            del table[oldest]

    def peers(self, now: float) -> tuple[PeerMotion, ...]:
        """The peers heard from within the timeout, sorted by id, as the planner takes them."""
        for table in (self._states, self._paths):
            for agent in [a for a, e in table.items() if now - e[2] > self.timeout]:
                del table[agent]
        out = []
        for agent in sorted(self._states):
            position, velocity, at = self._states[agent]
            shared = self._paths.get(agent)
            out.append(
                PeerMotion(
                    agent=agent,
                    position=position,
                    velocity=velocity,
                    age=max(0.0, now - at),
                    path=shared[0] if shared is not None else None,
                    path_dt=shared[1] if shared is not None else 0.1,
                    path_age=max(0.0, now - shared[2]) if shared is not None else 0.0,
                )
            )
        return tuple(out)


def planner_limits(settings: CoreSettings) -> PlannerLimits:
    """The planner's limits in workspace units from the core's settings (metres, seconds)."""
    scale = settings.workspace.scale
    dynamics = settings.dynamics
    return PlannerLimits(
        speed=dynamics.max_speed,
        turn_rate=float(getattr(dynamics, "turn_rate", 3.0)),
        decel=settings.decel_mps2 * scale,
        radius=settings.robot_radius_m * scale,
        separation=settings.min_separation_m * scale,
        margin=settings.planner_margin_m * scale,
        yield_margin=settings.yield_margin_m * scale,
        skid_steer=settings.skid_steer,
        horizon=settings.planner_horizon_s,
        dt=settings.dt,
    )


@dataclass(frozen=True)
class PlanCall:
    """One planner call as `LocalPlanning.trace` keeps it: the core's clock (s), the state
    and the controller's control (workspace units), the stall count (s) and the choice."""

    now: float
    state: FloatArray
    desired: FloatArray
    stalled: float
    plan: LocalPlan


class LocalPlanning:
    """The planner as the core calls it once a tick (after the controller, before Drive).

    `shortcut`: try `plan_in_the_open` first after a clear tick. Off by default: since
    `plan_motion` itself got cheaper (round 6, notes/h-plan-round6.md) the shortcut costs
    more than it saves (replay r03, `LocalPlanning.plan` 747-809 us per tick with it,
    707-763 without). Either way the same plans, bit for bit."""

    def __init__(self, settings: CoreSettings, shortcut: bool = False) -> None:
        self.settings = settings
        self.enabled = settings.local_planner and settings.dynamics.name in PLANNED_MODELS
        self.limits = planner_limits(settings)
        self.motion = PeerMotionBook(settings.agent, settings.peer_timeout)
        self.interventions = 0
        """Ticks the planner changed the controller's control (a counter for logs)."""
        self.last_penetration = 0.0
        self.trace: list[PlanCall] | None = None
        """When a list, every call's inputs and choice are appended (a diagnosis: `swarmctl
        bench ground --explain`); None (the default) keeps nothing."""
        self._stall = StallClock(STALL_RADIUS_M * settings.workspace.scale)
        self._shortcut = shortcut
        self._try_open = shortcut
        """Whether to try `plan_in_the_open` first: after a tick it answered or the planner
        did not change the controller's control (clear ticks come in runs). Only the cost
        depends on it: the shortcut answers what `plan_motion` would, or not at all."""
        self._zones: tuple[FloatArray, ...] = ()
        self._zone_boxes = zone_boxes(())

    def _boxes(self, zones: tuple[FloatArray, ...]) -> FloatArray:
        """The zones' bounding boxes, computed again only when the zones change (the same
        arrays: the core keeps them; the tuple is kept so their ids stay theirs)."""
        cached = self._zones
        if len(zones) != len(cached) or any(a is not b for a, b in zip(zones, cached, strict=True)):
            self._zones = zones
            self._zone_boxes = zone_boxes(zones)
        return self._zone_boxes

    def stalled_for(self, position: tuple[float, float], now: float) -> float:
        """Seconds the robot has stayed within `STALL_RADIUS_M` of where it was when the
        span began, up to `now` (`agents.stall_clock`: the bench's measure of standing)."""
        return self._stall.update(position, now)

    def plan(
        self,
        state: FloatArray,
        velocity: tuple[float, float],
        control: FloatArray,
        plan_positions: FloatArray,
        zones: tuple[FloatArray, ...],
        now: float,
        discs: FloatArray = NO_DISCS,
    ) -> LocalPlan | None:
        """The planner's choice for this tick, or None when it does not apply (disabled, or
        a dynamics model it does not search). `zones`: polygons, `discs` (D, 3): circles
        (centre x, centre y, radius), both in workspace units."""
        if not self.enabled:
            return None
        world = World(self.settings.workspace.lengths, zones, self.motion.peers(now), discs)
        min_speed = float(getattr(self.settings.dynamics, "min_speed", 0.0))
        here = np.asarray(state, dtype=np.float64).reshape(-1)
        stalled = self.stalled_for((float(here[0]), float(here[1])), now)
        args = (
            self.settings.agent,
            state,
            velocity,
            control,
            plan_positions,
            world,
            self.limits,
            min_speed,
            stalled,
        )
        local = plan_in_the_open(*args, boxes=self._boxes(zones)) if self._try_open else None
        self._try_open = local is not None
        if local is None:
            local = plan_motion(*args)
            self._try_open = self._shortcut and not local.intervened
        if self.trace is not None:
            self.trace.append(
                PlanCall(now, here.copy(), np.array(control, dtype=np.float64), stalled, local)
            )
        if local.intervened:
            self.interventions += 1
        self.last_penetration = local.penetration
        return local


__all__ = [
    "PLANNED_MODELS",
    "STALL_RADIUS_M",
    "LocalPlanning",
    "PeerMotionBook",
    "PlanCall",
    "planner_limits",
]
