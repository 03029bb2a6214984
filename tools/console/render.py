"""What the console's page reads, item by item: the JSON of an agent, event, command or
region, and target and coverage densities as small arrays.

Heat maps travel as small arrays: values scaled to 0..255 by their maximum (`max` is sent
alongside), one byte per cell, base64, rows of constant y from y = 0 up (`encode_grid`).
"""

from __future__ import annotations

import base64
from collections.abc import Sequence
from typing import Any

import numpy as np

from agents.basis import CosineBasis, FloatArray
from agents.roles import Role
from agents.targets import DEFAULT_RESOLUTION
from protocol.models import AgentState, Event, OperatorCommand, Region
from swarmd.books import target_from_books
from swarmd.zones import target_density

STALE_S = 2.0
"""An agent whose last state is older than this is shown as stale."""
TARGET_RESOLUTION = DEFAULT_RESOLUTION
"""Target grids use the daemons' raster so a shaded cell shows exactly where it lands."""


def encode_grid(values: FloatArray) -> dict[str, Any]:
    """A (G1, G2) density as {"w": G1, "h": G2, "max", "data": base64 of G2 rows of G1 bytes}.

    Byte v stands for v / 255 * max.
    """
    grid = np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    grid = np.clip(grid, 0.0, None)
    # Scaled by the larger of the peak and twice the mean, so a flat map reads as middling
    # rather than as all peak.
    top = max(float(grid.max()), 2.0 * float(grid.mean())) if grid.size else 0.0
    if top > 0:
        quantized = np.round(grid / top * 255.0).astype(np.uint8)
    else:
        quantized = np.zeros(grid.shape, dtype=np.uint8)
    return {
        "w": int(grid.shape[0]),
        "h": int(grid.shape[1]),
        "max": top,
        "data": base64.b64encode(np.ascontiguousarray(quantized.T).tobytes()).decode("ascii"),
    }


def target_grid(
    basis: CosineBasis,
    role: Role,
    events: Sequence[Event],
    commands: Sequence[OperatorCommand],
    resolution: int = TARGET_RESOLUTION,
    zones: Sequence[FloatArray] = (),
) -> FloatArray:
    """The density of `role`'s target for these events and commands, exactly as a daemon
    composes it (`swarmd.core`: active events, region specs seeded from the command ids,
    zero inside the no-go `zones`, (V, 2) polygons in workspace units)."""
    target = target_from_books(role, events, commands)
    return target_density(target, basis, zones, resolution)


def rounded(value: float, digits: int = 4) -> float:
    return round(float(value), digits)


def points_json(points: Sequence[tuple[float, float]] | None) -> list[list[float]] | None:
    if points is None:
        return None
    return [[rounded(x, 5), rounded(y, 5)] for x, y in points]


def region_json(region: Region) -> dict[str, Any]:
    if region.points is not None:
        return {"points": points_json(region.points)}
    return {"polygon": points_json(region.polygon)}


def event_json(event: Event) -> dict[str, Any]:
    return {
        "id": event.id,
        "kind": event.kind,
        "status": event.status,
        "x": rounded(event.position[0]),
        "y": rounded(event.position[1]),
        "sigma": list(event.sigma),
        "weight": event.weight,
        "origin": event.origin,
        "revision": event.revision,
        "time": event.time,
    }


def health_of(state: AgentState, age: float, alive: bool) -> tuple[str, str]:
    """("ok" | "warn" | "bad" | "lost", a short reason) for an agent."""
    vehicle = state.vehicle
    if not alive and age > STALE_S:
        return "lost", "offline"
    if age > STALE_S:
        return "warn", f"silent {age:.0f} s"
    if not vehicle.link:
        return "bad", "no vehicle link"
    if not vehicle.healthy:
        return "bad", vehicle.detail or "vehicle unhealthy"
    if vehicle.human_override:
        return "warn", "human override"
    if not alive:
        return "warn", "no liveliness token"
    return "ok", vehicle.mode


def agent_json(
    name: str, color: str, alive: bool, state: AgentState | None, age: float
) -> dict[str, Any]:
    """One agent as the page shows it: its latest `state` (None: only its token is known),
    heard `age` seconds ago."""
    entry: dict[str, Any] = {
        "name": name,
        "color": color,
        "alive": alive,
    }
    if state is None:
        entry.update(health="warn", health_text="token only, no state yet")
        return entry
    health, reason = health_of(state, age, alive)
    entry.update(
        role=state.role,
        x=rounded(state.position[0]),
        y=rounded(state.position[1]),
        heading=rounded(state.heading, 3),
        speed=rounded(state.speed),
        health=health,
        health_text=reason,
        mode=state.vehicle.mode,
        armed=state.vehicle.armed,
        metric=state.metric,
        peers=len(state.peers),
        phi_revision=state.phi_revision,
        events_known=state.events_known,
        command_id=state.command_id,
        age=rounded(age, 2),
        ticks=state.loop.ticks,
        overruns=state.loop.overruns,
        rejected=state.loop.rejected,
        lat=state.lat,
        lon=state.lon,
    )
    return entry


def command_json(operator: str, command: OperatorCommand, mine: bool, color: str) -> dict[str, Any]:
    """`operator`'s winning command; `mine`: the console's own operator sent it."""
    return {
        "id": command.id,
        "operator": operator,
        "mine": mine,
        "color": color,
        "action": command.action,
        "weight": command.weight,
        "revision": command.revision,
        "time": command.time,
        "regions": [region_json(r) for r in command.regions],
    }
