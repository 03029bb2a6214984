"""Builders of valid protocol messages and raw envelopes, shared by the tests.

Each builder returns a valid message with plain defaults; a test names only the fields it
cares about (`agent_state("r1", seq=3, position=(0.2, 0.4))`). For random valid messages
see `protocol_strategies` (Hypothesis).
"""

from __future__ import annotations

from typing import Any

import msgpack

from protocol import codec
from protocol.models import AgentState, Event, LoopStats, Message, VehicleInfo


def vehicle_info(mode: str = "SIM", detail: str = "") -> VehicleInfo:
    """An armed, healthy, linked vehicle the swarm commands (no human override)."""
    return VehicleInfo(
        mode=mode,
        armed=True,
        healthy=True,
        link=True,
        commanding=True,
        human_override=False,
        detail=detail,
    )


def loop_stats(**overrides: Any) -> LoopStats:
    """A 10 Hz loop with no overruns or rejections; `overrides` replace fields."""
    fields: dict[str, Any] = {
        "rate_hz": 10.0,
        "ticks": 1,
        "overruns": 0,
        "jitter_ms_p99": 0.0,
        "last_tick_ms": 1.0,
        "rejected": 0,
    }
    fields.update(overrides)
    return LoopStats(**fields)


def agent_state(agent: str, **overrides: Any) -> AgentState:
    """An explorer's state at the middle of the workspace; `overrides` replace fields."""
    fields: dict[str, Any] = {
        "agent": agent,
        "seq": 1,
        "time": 1.0,
        "role": "explorer",
        "position": (0.5, 0.5),
        "lat": None,
        "lon": None,
        "heading": 0.0,
        "speed": 0.0,
        "vehicle": vehicle_info(),
        "loop": loop_stats(),
        "peers": (),
        "metric": 0.1,
        "phi_revision": 1,
        "events_known": 0,
        "command_id": None,
    }
    fields.update(overrides)
    return AgentState(**fields)


def envelope(message: Message) -> dict[str, Any]:
    """The encoded `message` unpacked again: {"v": version, "t": tag, "b": body}."""
    data: dict[str, Any] = msgpack.unpackb(codec.encode(message), raw=False)
    return data


def pack(data: Any) -> bytes:
    """`data` as msgpack bytes (binary kept binary), to put hand-made envelopes on the wire."""
    packed: bytes = msgpack.packb(data, use_bin_type=True)
    return packed


def dd_event(event_id: str, x: float = 0.3, revision: int = 0, at: float = 0.0) -> Event:
    """An active DD from operator `op` at (x, 0.5), sent at wall time `at` (s)."""
    return Event(
        id=event_id,
        kind="dd",
        status="active",
        position=(x, 0.5),
        origin="op",
        time=at,
        revision=revision,
    )
