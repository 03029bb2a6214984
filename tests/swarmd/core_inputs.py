"""Pieces for driving one `AgentCore` by hand: settings, inputs, messages (no I/O)."""

from __future__ import annotations

from agents.dynamics import make_dynamics
from agents.roles import DEFAULT_ROLES
from protocol import codec, keys
from protocol.models import CkUpdate, Event, LoopStats, OperatorCommand, Region
from swarmd.core import CoreSettings
from swarmd.inputs import LinkChange, Received, Tick
from swarmd.vehicle.base import VehicleState
from swarmd.workspace import Workspace

SWARM = "s1"
ME = "a1"
LOOP = LoopStats(rate_hz=10.0, ticks=0, overruns=0, jitter_ms_p99=0.0, last_tick_ms=0.0, rejected=0)


def settings(agent: str = ME, **overrides: object) -> CoreSettings:
    base: dict[str, object] = {
        "swarm": SWARM,
        "agent": agent,
        "role": DEFAULT_ROLES["explorer"],
        "dynamics": make_dynamics("single_integrator", speed=0.05),
        "workspace": Workspace(20.0, 20.0),
        "ck_publish_hz": 2.0,
        "peer_timeout": 3.0,
    }
    base.update(overrides)
    return CoreSettings(**base)  # type: ignore[arg-type]


def tick(now: float, position_en: tuple[float, float] = (10.0, 10.0)) -> Tick:
    return Tick(now, 1_000_000.0 + now, VehicleState(stamp=now, position_en=position_en), LOOP)


def event(
    event_id: str = "ev1",
    revision: int = 0,
    kind: str = "ee",
    status: str = "active",
    position: tuple[float, float] = (0.3, 0.6),
) -> Event:
    return Event(
        id=event_id,
        kind=kind,  # type: ignore[arg-type]
        status=status,  # type: ignore[arg-type]
        position=position,
        origin="op1",
        time=100.0 + revision,
        revision=revision,
    )


def command(revision: int = 0, operator: str = "op1", action: str = "set") -> OperatorCommand:
    regions = (Region(points=((0.2, 0.2), (0.3, 0.3))),) if action == "set" else ()
    return OperatorCommand(
        id=f"c{revision}",
        operator=operator,
        time=200.0 + revision,
        action=action,  # type: ignore[arg-type]
        regions=regions,
        revision=revision,
    )


def ck(agent: str = "a2", seq: int = 0, weight: float = 1.0, value: float = 0.0) -> CkUpdate:
    coefficients = (value,) * 100
    # Stamped at the wall clock of `tick` (1e6 + now): within the live window.
    return CkUpdate(
        agent=agent, seq=seq, time=1_000_000.0, weight=weight, k=10, coefficients=coefficients
    )


def put_event(message: Event, now: float = 0.0, via: str = "put") -> Received:
    return Received(keys.event_key(SWARM, message.id), codec.encode(message), now, via)  # type: ignore[arg-type]


def put_command(message: OperatorCommand, now: float = 0.0) -> Received:
    return Received(keys.command_key(SWARM, message.operator), codec.encode(message), now)


def put_ck(message: CkUpdate, now: float = 0.0) -> Received:
    return Received(keys.ck_key(SWARM, message.agent), codec.encode(message), now)


def alive(agent: str, now: float = 0.0, up: bool = True) -> LinkChange:
    return LinkChange(keys.alive_key(SWARM, agent), up, now)
