"""The in-process swarm simulator: N agent cores, simulated vehicles, a simulated network.

Every agent runs the daemon's own `AgentCore` on a `SimVehicle`; c_k messages go through the
wire codec and reach each peer after the network's delay unless lost; an agent that stops
publishing expires from its peers' view after the timeout, as over Zenoh. Events and
commands are delivered reliably to agents that are online, and an agent that (re)joins
learns what its online peers know, as the daemons' queries do. A stalled agent (a `stall`
step: its process starved of CPU) neither ticks nor reads its messages until the stall ends,
then reads them all before its next tick, as a daemon's drain does; its vehicle drives on
under the last command and is recorded where it really is. Deterministic for a seed.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agents.dynamics import Dynamics, make_dynamics
from agents.roles import DEFAULT_ROLES, Role
from protocol import codec, keys
from protocol.models import AgentState, CkUpdate, Event, LoopStats, OperatorCommand, Zone
from swarmd.core import AgentCore, CoreSettings
from swarmd.effects import Drive, Publish
from swarmd.inputs import Received, Tick, Via
from swarmd.vehicle.sim import SimVehicle
from swarmd.workspace import Workspace
from tools.logs.record import RunRecord
from tools.sim.scenario import AgentSpec, DynamicsSpec, Scenario
from tools.sim.timeline import OperatorLog


@dataclass(frozen=True)
class ResolvedAgent:
    id: str
    role: str
    dynamics: DynamicsSpec
    start: tuple[float, float]
    heading: float
    join_at: float


VehicleFactory = Callable[[ResolvedAgent, Dynamics, Workspace], Any]
"""(agent, its dynamics, the workspace) -> the agent's vehicle (`read`, `send`, `stop`, and
`dynamics` and `state` in units for a stalled agent's samples)."""


def resolve_agents(scenario: Scenario) -> list[ResolvedAgent]:
    """The scenario's agents with their starts filled in (seeded, inside the workspace)."""
    workspace = Workspace(scenario.workspace.width, scenario.workspace.height)
    l1, l2 = workspace.lengths
    rng = np.random.default_rng(scenario.seed)
    specs = [AgentSpec(id=f"{scenario.swarm.prefix}{i + 1}") for i in range(scenario.swarm.count)]
    specs += list(scenario.agents)
    out = []
    for spec in specs:
        # Draw for every agent, used or not, so adding a start to one keeps the others'.
        drawn = (float(rng.uniform(0.05, 0.95) * l1), float(rng.uniform(0.05, 0.95) * l2))
        heading = float(rng.uniform(-np.pi, np.pi))
        out.append(
            ResolvedAgent(
                id=spec.id,
                role=spec.role or scenario.swarm.role,
                dynamics=spec.dynamics or scenario.swarm.dynamics,
                start=spec.start if spec.start is not None else drawn,
                heading=spec.heading if spec.start is not None else heading,
                join_at=spec.join_at,
            )
        )
    ids = [a.id for a in out]
    if len(set(ids)) != len(ids):
        raise ValueError(f"agent ids must be unique, got {ids}")
    return out


def core_settings(
    scenario: Scenario,
    agent: ResolvedAgent,
    roles: dict[str, Role],
    use_liveliness: bool = False,
    overrides: dict[str, Any] | None = None,
) -> CoreSettings:
    """The core's settings for `agent`; `overrides` replaces fields (benchmarks' variants)."""
    workspace = Workspace(scenario.workspace.width, scenario.workspace.height)
    if agent.role not in roles:
        raise ValueError(f"agent {agent.id}: unknown role {agent.role!r}; known: {sorted(roles)}")
    dynamics = make_dynamics(agent.dynamics.model, **agent.dynamics.limits())
    settings = CoreSettings(
        swarm="sim",
        agent=agent.id,
        role=roles[agent.role],
        dynamics=dynamics,
        workspace=workspace,
        k=scenario.k,
        rate_hz=1.0 / scenario.dt,
        ck_publish_hz=scenario.network.ck_rate,
        peer_timeout=scenario.network.timeout,
        memory=scenario.memory,
        controller=scenario.controller,
        use_liveliness=use_liveliness,
        local_planner=scenario.planner.enabled,
        min_separation_m=scenario.planner.min_separation_m,
        robot_radius_m=scenario.planner.robot_radius_m,
    )
    return dataclasses.replace(settings, **overrides) if overrides else settings


@dataclass(order=True)
class _Delivery:
    due: float
    order: int
    receiver: str = field(compare=False)
    key: str = field(compare=False)
    payload: bytes = field(compare=False)
    via: Via = field(compare=False, default="put")


def message_key(swarm: str, message: CkUpdate | Event | OperatorCommand | Zone) -> str:
    """The key a message travels on, as the daemons publish it."""
    if isinstance(message, CkUpdate):
        return keys.ck_key(swarm, message.agent)
    if isinstance(message, Event):
        return keys.event_key(swarm, message.id)
    if isinstance(message, Zone):
        return keys.zone_key(swarm, message.id)
    return keys.command_key(swarm, message.operator)


class InProcessSwarm:
    def __init__(
        self,
        scenario: Scenario,
        roles: dict[str, Role] | None = None,
        overrides: dict[str, Any] | None = None,
        vehicle_factory: VehicleFactory | None = None,
    ) -> None:
        """`vehicle_factory(agent, dynamics, workspace)`: each agent's vehicle (default: the
        kinematic `SimVehicle`; `tools.mavsim.replica` replays a MAVLink rover)."""
        self.scenario = scenario
        self.roles = dict(DEFAULT_ROLES) if roles is None else roles
        self.agents = resolve_agents(scenario)
        self.workspace = Workspace(scenario.workspace.width, scenario.workspace.height)
        self.cores = {
            a.id: AgentCore(core_settings(scenario, a, self.roles, overrides=overrides))
            for a in self.agents
        }
        self.vehicles: dict[str, Any] = {
            a.id: (
                vehicle_factory(
                    a, make_dynamics(a.dynamics.model, **a.dynamics.limits()), self.workspace
                )
                if vehicle_factory is not None
                else SimVehicle(
                    make_dynamics(a.dynamics.model, **a.dynamics.limits()),
                    self.workspace,
                    a.start,  # workspace units, as the vehicle integrates them
                    a.heading,
                )
            )
            for a in self.agents
        }
        self.online: set[str] = set()
        # Stalled agents: when each stall ends, and what reached the agent meanwhile.
        self.stalled: dict[str, float] = {}
        self.backlog: dict[str, list[_Delivery]] = {}
        self.operator = OperatorLog()
        self.rng = np.random.default_rng(scenario.seed + 1_000_003)
        self._queue: list[_Delivery] = []
        self._order = itertools.count()
        self.record = RunRecord.for_scenario(scenario, {a.id: a.role for a in self.agents})

    def _send(
        self,
        receiver: str,
        message: CkUpdate | Event | OperatorCommand | Zone,
        now: float,
        via: Via = "put",
    ) -> None:
        self._send_bytes(receiver, message_key("sim", message), codec.encode(message), now, via)

    def _send_bytes(self, receiver: str, key: str, payload: bytes, now: float, via: Via) -> None:
        heapq.heappush(
            self._queue,
            _Delivery(
                now + self.scenario.network.delay, next(self._order), receiver, key, payload, via
            ),
        )

    def _join(self, agent: str, now: float) -> None:
        self.online.add(agent)
        # The joiner asks the others what they know, and they learn what it knows: the
        # daemons' anti-entropy queries, answered as the core answers them.
        for peer in sorted(self.online - {agent}):
            for event in self.cores[peer].events.all():
                self._send(agent, event, now, "reply")
            for command in self.cores[peer].commands.latest():
                self._send(agent, command, now, "reply")
            for event in self.cores[agent].events.all():
                self._send(peer, event, now, "reply")
            for command in self.cores[agent].commands.latest():
                self._send(peer, command, now, "reply")
            for zone in self.cores[peer].zones.all():
                self._send(agent, zone, now, "reply")
            for zone in self.cores[agent].zones.all():
                self._send(peer, zone, now, "reply")

    def _apply(self, step_index: int, now: float) -> None:
        step = self.scenario.timeline[step_index]
        if step.do == "drop":
            assert step.agent is not None
            self.online.discard(step.agent)
            self.vehicles[step.agent].stop(now)
            self.record.note(now, f"{step.agent} drops")
            return
        if step.do == "join":
            assert step.agent is not None
            self._join(step.agent, now)
            self.record.note(now, f"{step.agent} joins")
            return
        if step.do == "stall":
            assert step.for_s is not None
            for agent in [step.agent] if step.agent is not None else sorted(self.online):
                self.stalled[agent] = max(self.stalled.get(agent, now), now + step.for_s)
                self.backlog.setdefault(agent, [])
            self.record.note(now, f"{step.agent or 'every agent'} stalls for {step.for_s:g} s")
            return
        message = self.operator.message_for(step, now)
        assert message is not None
        self.record.apply(now, message)
        for receiver in sorted(self.online):
            self._send(receiver, message, now)

    def run(self) -> RunRecord:
        scenario = self.scenario
        steps = round(scenario.duration / scenario.dt)
        pending = sorted(range(len(scenario.timeline)), key=lambda i: scenario.timeline[i].at)
        joins = {a.id: a.join_at for a in self.agents}
        for n in range(steps + 1):
            now = n * scenario.dt
            for agent, at in sorted(joins.items()):
                if at <= now + 1e-9 and agent not in self.online and at >= 0:
                    self._join(agent, now)
                    joins[agent] = -1.0
            while pending and scenario.timeline[pending[0]].at <= now + 1e-9:
                self._apply(pending.pop(0), now)
            while self._queue and self._queue[0].due <= now + 1e-9:
                delivery = heapq.heappop(self._queue)
                if delivery.receiver in self.stalled:
                    self.backlog[delivery.receiver].append(delivery)
                elif delivery.receiver in self.online:
                    self.cores[delivery.receiver].feed(
                        Received(delivery.key, delivery.payload, now, delivery.via)
                    )
            loop = LoopStats(
                rate_hz=1.0 / scenario.dt,
                ticks=n,
                overruns=0,
                jitter_ms_p99=0.0,
                last_tick_ms=0.0,
                rejected=0,
            )
            for agent in sorted(self.online):
                vehicle = self.vehicles[agent]
                state = vehicle.read(now)
                core = self.cores[agent]
                if agent in self.stalled:
                    if now < self.stalled[agent] - 1e-9:
                        self._sample_stalled(agent, now)
                        continue
                    del self.stalled[agent]
                    for delivery in self.backlog.pop(agent, []):
                        if agent in self.online:
                            core.feed(Received(delivery.key, delivery.payload, now, delivery.via))
                effects = core.feed(Tick(now, now, state, loop))
                tick_state = core.state
                assert tick_state is not None
                self.record.sample(
                    now,
                    agent,
                    tick_state.position,
                    tick_state.peers,
                    tick_state.metric,
                    tick_state.phi_revision,
                )
                for effect in effects:
                    if isinstance(effect, Drive) and n < steps:
                        vehicle.send(effect.command, now)
                    elif isinstance(effect, Publish) and isinstance(
                        effect.message, CkUpdate | AgentState
                    ):
                        # c_k and states both reach the peers (states carry the positions and
                        # velocities their local planners keep clear of).
                        payload = codec.encode(effect.message)
                        for peer in sorted(self.online - {agent}):
                            if self.rng.random() >= scenario.network.loss:
                                self._send_bytes(peer, effect.key, payload, now, "put")
        return self.record

    def _sample_stalled(self, agent: str, now: float) -> None:
        """Record a stalled agent where its vehicle is, with its last state's view."""
        vehicle = self.vehicles[agent]
        last = self.cores[agent].state
        x, y = vehicle.dynamics.position(vehicle.state)[0]
        position = self.workspace.clamp((float(x), float(y)))
        peers = last.peers if last is not None else ()
        metric = last.metric if last is not None else float("nan")
        revision = last.phi_revision if last is not None else 0
        self.record.sample(now, agent, position, peers, metric, revision)
