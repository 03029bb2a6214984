"""The core's control step: its own statistics, the swarm's, the controller, the state.

`ControlStep` is the half of `swarmd.core.AgentCore` that runs at every tick (the other half
admits what arrives and keeps the books): it extends the agent's own time average, combines
it with the peers' running sum, asks the controller for the next control, and builds the
state and c_k the tick publishes. Pure: no I/O, no clock; `now` comes with every call.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.basis import CosineBasis, FloatArray, ergodic_metric
from agents.controller import Controller, ErgodicController, SMCController
from agents.dynamics import Dynamics
from agents.held_path import held_path
from agents.intent import dequantize_path, intended_path, quantize_path
from agents.stats import TimeAverage, combine
from agents.swarm_sum import SwarmSum
from protocol import limits
from protocol.models import AgentState, CkUpdate, LoopStats, VehicleInfo
from swarmd.books import CommandBook, EventBook
from swarmd.local_planning import LocalPlanning
from swarmd.peers import PeerTable
from swarmd.settings import CoreSettings
from swarmd.vehicle.base import VehicleCommand, VehicleState

# A position gap longer than this (no fresh telemetry) restarts the trajectory segment
# instead of crediting the straight line between the two fixes as covered.
MAX_CREDITED_GAP_S = 1.0
# Ticks of the peers' shared paths the controller is told about (about its horizon).
AHEAD_TICKS = 3
# A fix this many ticks or more after the last one ends a stall of the controller (a
# starved process): the path its vehicle drove under the held command is credited.
STALL_TICKS = 1.5
# How far (units, plus two ticks of the held speed) a fix after a stall may lie from where
# the held command leads for that path to count as the one driven.
STALL_TOLERANCE = 0.02


@dataclass(frozen=True)
class TickOutput:
    command: VehicleCommand
    ck: CkUpdate | None
    state: AgentState
    phi_changed: bool
    metric: float
    peers: tuple[str, ...]


def make_controller(
    name: str, basis: CosineBasis, dynamics: Dynamics, dt: float, options: dict[str, float]
) -> Controller:
    if name == "ergodic":
        return ErgodicController(basis, dynamics, dt, **options)
    if name == "smc":
        return SMCController(basis, dynamics, dt)
    raise ValueError(f"unknown controller {name!r}; choose 'ergodic' or 'smc'")


class ControlStep:
    """The tick half of the core (see the module docstring); `AgentCore` owns the state."""

    settings: CoreSettings
    basis: CosineBasis
    stats: TimeAverage
    swarm_sum: SwarmSum
    controller: Controller
    peers: PeerTable
    phik: FloatArray
    phi_revision: int
    last_state: AgentState | None
    last_metric: float
    _events: EventBook
    _commands: CommandBook
    _phi_changed_since_tick: bool
    _seq: int
    _state_seq: int
    _last_tick: float | None
    _last_fresh: float | None
    _last_ck_publish: float
    _tick_index: int
    """The next tick's slot on the clock: ticks of dt since the first (`_tick_origin`)."""
    _tick_origin: float | None
    _plan: tuple[tuple[float, float], FloatArray] | None
    """Where the agent was and its planned positions (H, 2) units, for the intended path."""
    planning: LocalPlanning
    _held: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] | None = None
    """A single integrator's fix (units), the velocity (units/s) commanded from there (held
    until the next command) and the one commanded before (held until this one reached the
    vehicle): `held_path` through a stall."""
    _stall: tuple[float, float] = (-math.inf, 0.0)
    """When this agent's last stall ended (`now`) and how long it lasted beyond a tick (s):
    the peers' silence during it was ours, not theirs (`swarm_statistics`)."""

    def digest(self) -> str:
        raise NotImplementedError

    def _sent_age(self, sent: float, now: float) -> float:
        raise NotImplementedError

    def no_go_zones(self) -> tuple[FloatArray, ...]:
        raise NotImplementedError

    def planner_discs(self) -> FloatArray:
        raise NotImplementedError

    def _update_statistics(
        self, position: tuple[float, float], now: float, last_tick_s: float = 0.0
    ) -> None:
        """Extend the own statistics to `position` at `now`; `last_tick_s`: by when after
        the last fix its command reached the vehicle, at the latest."""
        last = self._last_fresh
        if (
            self.stats.started
            and last is not None
            and self._credit_stall(position, now - last, last_tick_s)
        ):
            pass
        elif not self.stats.started or last is None or now - last > MAX_CREDITED_GAP_S:
            self.stats.start(position)
        else:
            self.stats.add(position, now - last)
        self._last_fresh = now

    def _credit_stall(self, position: tuple[float, float], gap: float, switch_by: float) -> bool:
        """Credit a stall's `gap` seconds along the path the held command drove, when the
        fix at `position` shows the vehicle drove it (`agents.held_path`); else False."""
        dt = self.settings.dt
        held = self._held
        if held is None or gap < STALL_TICKS * dt:
            return False
        start, velocity, before = held
        tolerance = STALL_TOLERANCE + 2.0 * dt * math.hypot(*velocity)
        path = held_path(
            np.asarray(start),
            np.asarray(velocity),
            np.asarray(position),
            gap,
            dt,
            self.basis.lengths,
            tolerance,
            np.asarray(before),
            switch_by,
        )
        if path is None:
            return False
        step = gap / (path.shape[0] - 1)
        for point in path[1:]:
            self.stats.add(point, step)
        return True

    def _slot(self, now: float) -> int:
        """The tick slot of `now` on the clock (ticks of dt since the first tick)."""
        if self._tick_origin is None:
            return 0
        return round((now - self._tick_origin) / self.settings.dt)

    def _take_into_sum(
        self, message: CkUpdate, now: float, coefficients: FloatArray | None = None
    ) -> None:
        """A taken c_k (and the sender's intended path) replaces the sender's part of the sum;
        `coefficients`: `message.as_array()` when the caller already has it."""
        # The sum stands at the last tick run; after a stall it is moved to the slot before
        # now first (as the next tick would), so that the new part's predicted samples are
        # credited from now on, not all at once for slots that passed before it came.
        self.swarm_sum.advance(max(self._slot(now) - 1, self._tick_index - 1))
        plan = None
        if message.plan:
            path = dequantize_path(message.plan, self.basis.lengths)
            if abs(message.plan_dt - self.settings.dt) <= 1e-6 * self.settings.dt:
                plan = path
            self.planning.motion.note_path(
                message.agent, path, message.plan_dt, now, self._sent_age(message.time, now)
            )
        if coefficients is None:
            coefficients = message.as_array()
        self._into_sum(message.agent, coefficients, message.weight, plan)

    def _into_sum(
        self, agent: str, coefficients: FloatArray, weight: float, plan: FloatArray | None
    ) -> bool:
        """Put a peer's part into the sum; a part too large to sum (it overflows) is left out."""
        try:
            self.swarm_sum.receive(agent, coefficients, weight, plan)
        except ValueError:
            self.swarm_sum.drop(agent)
            return False
        return True

    def _peers_ahead(self, peers: int) -> FloatArray | None:
        """The counting peers' predicted mean F_k per agent-second over the next ticks, from
        their shared paths; None when their paths cover less than a tick each."""
        increments, seconds = self.swarm_sum.ahead(AHEAD_TICKS)
        if peers == 0 or seconds < peers * self.settings.dt:
            return None
        return increments / seconds

    def swarm_statistics(self, now: float) -> tuple[FloatArray, float, tuple[str, ...]]:
        """The swarm's c_k (K, K), its weight (s) and the peers that count in it.

        Own statistics plus the running sum of the counting peers' parts (`SwarmSum`); a
        peer that stopped counting is taken out, one that counts again (liveliness back
        before its c_k expired) is put back from its last c_k.
        """
        # A peer's silence while this agent itself stalled was ours: it counts for
        # `peer_timeout` of our running time (until then its queued messages came in).
        ended, lost = self._stall
        grace = lost if now - ended < self.settings.peer_timeout else 0.0
        counting = self.peers.counting(now - grace)
        ids = tuple(p.agent for p in counting)
        total = self.swarm_sum
        if not total.finite:
            total.clear()
        if total.peers != ids:
            keep = set(ids)
            for agent in total.peers:
                if agent not in keep:
                    total.drop(agent)
            for peer in counting:
                if peer.agent not in total and peer.coefficients is not None:
                    self._into_sum(peer.agent, peer.coefficients, peer.weight, None)
        own_weight = self.stats.weight
        weight = own_weight + total.weight
        if weight <= 0.0 or not counting:
            parts = [(self.stats.coefficients(), own_weight)]
            parts += [(p.coefficients, p.weight) for p in counting if p.coefficients is not None]
            ck, weight = combine(parts)
            return ck, weight, ids
        own_integral = self.stats.coefficients() * own_weight
        return (own_integral + total.integral) / weight, weight, ids

    def tick(
        self, now: float, wall_time: float, vehicle: VehicleState, loop: LoopStats
    ) -> TickOutput:
        """One control step at `now` (the shell's monotonic clock, seconds).

        `wall_time` stamps outgoing messages; `loop` is the shell's own timing record.
        """
        settings = self.settings
        workspace = settings.workspace
        phi_changed, self._phi_changed_since_tick = self._phi_changed_since_tick, False
        position = workspace.clamp(workspace.to_units(vehicle.position_en))
        velocity = workspace.to_units(vehicle.velocity_en)
        if self._last_tick is not None and now - self._last_tick >= STALL_TICKS * settings.dt:
            self._stall = (now, now - self._last_tick - settings.dt)
        if vehicle.fresh:
            # The last tick's command reached the vehicle within that tick, and within one
            # period: a later switch is too ambiguous to credit (see `held_path`).
            switch_by = min(loop.last_tick_ms / 1000.0, settings.dt)
            self._update_statistics(position, now, switch_by)
        self._last_tick = now
        # The peers' predicted samples are credited per slot of dt on the clock, not per
        # call: a late tick (a starved shell skipped slots) credits every slot it missed, as
        # the peers drove through them; a tick in the slot of the last credits none.
        if self._tick_origin is None:
            self._tick_origin = now
        index = max(round((now - self._tick_origin) / settings.dt), self._tick_index - 1)
        self.swarm_sum.advance(index)
        self._tick_index = index + 1

        swarm_ck, swarm_weight, peer_ids = self.swarm_statistics(now)
        metric = ergodic_metric(self.basis, swarm_ck, self.phik)
        self.last_metric = metric

        state = settings.dynamics.state_from(position, velocity, vehicle.heading)
        if vehicle.fresh:
            output = self.controller.step(
                state,
                self.stats.coefficients(),
                self.stats.weight,
                swarm_ck,
                swarm_weight,
                1 + len(peer_ids),
                self.phik,
                self._peers_ahead(len(peer_ids)),
            )
            control = output.control
            planned = settings.dynamics.position(output.plan) if len(output.plan) else output.plan
            local = self.planning.plan(
                state,
                velocity,
                control,
                planned.reshape(-1, 2),
                self.no_go_zones(),
                now,
                self.planner_discs(),
            )
            if local is not None:
                # The planner's choice, and its rollout as the path the peers are told.
                control, planned = local.control, local.path
            command = self._vehicle_command(state, control, planned)
            self._plan = (position, planned)
            if settings.dynamics.name == "single_integrator" and len(command.control) == 2:
                velocity = (command.control[0], command.control[1])
                before = self._held[1] if self._held is not None else velocity
                self._held = (position, velocity, before)
        else:
            command = VehicleCommand(stop=True)
            self._plan = None
            self._held = None

        ck_message = None
        # Half a tick of slack: tick start times jitter, and a tick a hair early must not
        # skip its publish (that turned 2 Hz into 1.8 Hz).
        if now - self._last_ck_publish >= 1.0 / settings.ck_publish_hz - 0.5 * settings.dt:
            ck_message = CkUpdate.from_array(
                settings.agent,
                self._seq,
                wall_time,
                min(self.stats.weight, limits.MAX_CK_WEIGHT_S),
                self.stats.coefficients(),
            )
            if self._plan is not None and settings.plan_points >= 2:
                fields = ck_message.model_dump()
                here, plan = self._plan
                path = intended_path(
                    np.asarray(here),
                    plan,
                    settings.plan_points,
                    self.basis.lengths,
                )
                fields["plan"] = quantize_path(path, self.basis.lengths)
                fields["plan_dt"] = settings.dt
                ck_message = CkUpdate.model_validate(fields)
            self._seq += 1
            self._last_ck_publish = now

        speed = math.hypot(*velocity)
        active = self._commands.active()
        agent_state = AgentState(
            agent=settings.agent,
            seq=self._state_seq,
            time=wall_time,
            role=settings.role.name,
            # Clamped to the model's bounds: our own state must always be sendable.
            position=limits.clamp_state_position(position),
            lat=vehicle.lat,
            lon=vehicle.lon,
            heading=float(math.atan2(math.sin(vehicle.heading), math.cos(vehicle.heading))),
            speed=min(speed, limits.MAX_SPEED),
            vehicle=VehicleInfo(
                mode=vehicle.mode,
                armed=vehicle.armed,
                healthy=vehicle.healthy,
                link=vehicle.link,
                commanding=vehicle.commanding,
                human_override=vehicle.human_override,
                detail=vehicle.detail[:200],
                phase=vehicle.phase[:32],
            ),
            loop=loop,
            peers=peer_ids,
            metric=min(metric, limits.MAX_METRIC),
            phi_revision=self.phi_revision,
            events_known=len(self._events),
            command_id=active[-1].id if active else None,
            digest=self.digest(),
        )
        self._state_seq += 1
        self.last_state = agent_state
        return TickOutput(command, ck_message, agent_state, phi_changed, metric, peer_ids)

    def state_between_ticks(self, wall_time: float) -> AgentState | None:
        """The last tick's state with what changed since (phi, events, command), for peers
        and operators who should not wait for the next tick to see an event taken.

        Reads the core without changing it, so replay is unaffected; `seq` stays the tick's.
        """
        if self.last_state is None:
            return None
        active = self._commands.active()
        return self.last_state.model_copy(
            update={
                "time": wall_time,
                "phi_revision": self.phi_revision,
                "events_known": len(self._events),
                "command_id": active[-1].id if active else None,
                "digest": self.digest(),
            }
        )

    def _vehicle_command(
        self, state: FloatArray, control: FloatArray, planned: FloatArray
    ) -> VehicleCommand:
        """The command for the vehicle: `control` held for a tick, and the planned positions
        (H, 2) units ahead as the path (metres)."""
        settings = self.settings
        dynamics = settings.dynamics
        workspace = settings.workspace
        dt = settings.dt
        here = dynamics.position(state)[0]
        ahead = workspace.clamp(tuple(dynamics.position(dynamics.step(state, control, dt))[0]))
        # The planar velocity that reaches the next planned point, cut at the walls, so a
        # velocity-target driver never aims outside the workspace.
        vx = (ahead[0] - here[0]) / dt
        vy = (ahead[1] - here[1]) / dt
        scale = workspace.scale
        # Clamped into the field and in metres, as `Workspace.clamp` and `to_metres` do per
        # point (the same floats), for the whole path at once.
        path: tuple[tuple[float, float], ...] = ()
        if len(planned):
            l1, l2 = workspace.lengths
            points = np.asarray(planned, dtype=np.float64).reshape(-1, 2)
            upper = np.array((l1, l2))
            # np.where, not np.clip: min/max keep -0.0 and NaN as `clamp` does.
            clamped = np.where(points < 0.0, 0.0, points)
            clamped = np.where(clamped > upper, upper, clamped) / scale
            path = tuple(map(tuple, clamped.tolist()))  # the same pairs of floats
        return VehicleCommand(
            velocity_en=(vx / scale, vy / scale),
            path_en=path,
            control=tuple(float(c) for c in control),
            yaw_rate=float(control[1]) if dynamics.name == "unicycle" else None,
        )
