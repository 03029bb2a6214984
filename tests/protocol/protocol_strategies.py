"""Hypothesis strategies for valid protocol messages, shared by the protocol tests."""

from __future__ import annotations

import math
from typing import Any

from hypothesis import strategies as st

from protocol import (
    MAX_K,
    AgentState,
    CkUpdate,
    ControlRequest,
    Event,
    LoopStats,
    OperatorCommand,
    Region,
    VehicleInfo,
    Zone,
    limits,
)
from protocol.geometry import polygon_area, polygon_crossing
from protocol.models import MIN_ZONE_AREA

ids = st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}", fullmatch=True)
short_ids = st.from_regex(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,11}", fullmatch=True)
finite = st.floats(allow_nan=False, allow_infinity=False)
non_neg = st.floats(min_value=0, allow_nan=False, allow_infinity=False)
positive = st.floats(min_value=0, exclude_min=True, allow_nan=False, allow_infinity=False)
counts = st.integers(min_value=0, max_value=2**63 - 1)
revisions = st.integers(min_value=0, max_value=limits.MAX_REVISION)
times = st.floats(min_value=limits.MIN_TIME_S, max_value=limits.MAX_TIME_S)
unit = st.floats(min_value=0, max_value=1)
coordinates = st.floats(
    min_value=-limits.POSITION_TOLERANCE, max_value=1 + limits.POSITION_TOLERANCE
)
points = st.tuples(coordinates, coordinates)
state_coordinates = st.floats(
    min_value=-limits.STATE_POSITION_MARGIN, max_value=1 + limits.STATE_POSITION_MARGIN
)
state_points = st.tuples(state_coordinates, state_coordinates)
unit_points = st.tuples(unit, unit)
weights = st.floats(min_value=limits.MIN_WEIGHT, max_value=limits.MAX_WEIGHT)
variances = st.floats(min_value=limits.MIN_VARIANCE, max_value=limits.MAX_VARIANCE)


def ck_updates(min_k: int = 1, max_k: int = MAX_K) -> st.SearchStrategy[CkUpdate]:
    def build(k: int) -> st.SearchStrategy[CkUpdate]:
        return st.builds(
            CkUpdate,
            agent=ids,
            seq=revisions,
            time=times,
            weight=st.floats(min_value=0, max_value=limits.MAX_CK_WEIGHT_S),
            k=st.just(k),
            coefficients=st.lists(
                st.floats(width=32, allow_nan=False, allow_infinity=False),
                min_size=k * k,
                max_size=k * k,
            ).map(tuple),
        )

    return st.integers(min_value=min_k, max_value=max_k).flatmap(build)


vehicles = st.builds(
    VehicleInfo,
    mode=st.sampled_from(["GUIDED", "HOLD", "MANUAL", "RTL", "SIM", "UNKNOWN"])
    | st.text(max_size=32),
    armed=st.booleans(),
    healthy=st.booleans(),
    link=st.booleans(),
    commanding=st.booleans(),
    human_override=st.booleans(),
    detail=st.text(max_size=200),
)

loops = st.builds(
    LoopStats,
    rate_hz=st.floats(min_value=0, max_value=limits.MAX_RATE_HZ, exclude_min=True),
    ticks=counts,
    overruns=counts,
    jitter_ms_p99=st.floats(min_value=0, max_value=limits.MAX_DURATION_MS),
    last_tick_ms=st.floats(min_value=0, max_value=limits.MAX_DURATION_MS),
    rejected=counts,
)


def agent_states(
    position: st.SearchStrategy[Any] = state_points,
) -> st.SearchStrategy[AgentState]:
    return st.builds(
        AgentState,
        agent=ids,
        seq=revisions,
        time=times,
        role=short_ids,
        position=position,
        lat=st.none() | st.floats(min_value=-90, max_value=90),
        lon=st.none() | st.floats(min_value=-180, max_value=180),
        heading=st.floats(min_value=-limits.MAX_HEADING, max_value=limits.MAX_HEADING),
        speed=st.floats(min_value=0, max_value=limits.MAX_SPEED),
        vehicle=vehicles,
        loop=loops,
        peers=st.lists(short_ids, max_size=8).map(tuple),
        metric=st.floats(min_value=0, max_value=limits.MAX_METRIC),
        phi_revision=counts,
        events_known=counts,
        command_id=st.none() | ids,
    )


def events(
    position: st.SearchStrategy[Any] = points, event_id: st.SearchStrategy[str] = ids
) -> st.SearchStrategy[Event]:
    return st.builds(
        Event,
        id=event_id,
        kind=st.sampled_from(["ee", "dd"]),
        status=st.sampled_from(["active", "cleared"]),
        position=position,
        sigma=st.tuples(variances, variances),
        weight=weights,
        origin=ids,
        time=times,
        revision=revisions,
    )


def regions(point: st.SearchStrategy[Any] = points) -> st.SearchStrategy[Region]:
    return st.builds(
        Region, points=st.lists(point, min_size=1, max_size=12).map(tuple)
    ) | st.builds(Region, polygon=st.lists(point, min_size=3, max_size=12).map(tuple))


def commands(
    point: st.SearchStrategy[Any] = points, operator: st.SearchStrategy[str] = ids
) -> st.SearchStrategy[OperatorCommand]:
    common: dict[str, st.SearchStrategy[Any]] = {
        "id": ids,
        "operator": operator,
        "time": times,
        "weight": weights,
        "revision": revisions,
    }
    set_cmd = st.builds(
        OperatorCommand,
        action=st.just("set"),
        regions=st.lists(regions(point), min_size=1, max_size=3).map(tuple),
        **common,
    )
    clear_cmd = st.builds(OperatorCommand, action=st.just("clear"), regions=st.just(()), **common)
    return set_cmd | clear_cmd


controls = st.builds(
    ControlRequest,
    agent=ids,
    operator=ids,
    time=times,
    action=st.sampled_from(["resume", "hold"]),
)


@st.composite
def star_polygons(draw: st.DrawFn) -> tuple[tuple[float, float], ...]:
    """Simple polygons: vertices around a centre at increasing angles (star-shaped)."""
    n = draw(st.integers(3, 12))
    cx = draw(st.floats(0.1, 0.9))
    cy = draw(st.floats(0.1, 0.9))
    turn = 2 * math.pi / n
    points = []
    for k in range(n):
        angle = k * turn + draw(st.floats(0, 0.4)) * turn
        radius = draw(st.floats(0.01, 0.1))
        points.append((cx + radius * math.cos(angle), cy + radius * math.sin(angle)))
    return tuple(points)


def zones(zone_id: st.SearchStrategy[str] = ids) -> st.SearchStrategy[Zone]:
    polygon = star_polygons().filter(
        lambda p: abs(polygon_area(p)) >= MIN_ZONE_AREA and polygon_crossing(p) is None
    )
    return st.builds(
        Zone,
        id=zone_id,
        polygon=polygon,
        status=st.sampled_from(["active", "cleared"]),
        operator=ids,
        time=times,
        revision=revisions,
    )


def messages() -> st.SearchStrategy[Any]:
    return st.one_of(ck_updates(max_k=12), agent_states(), events(), commands(), controls, zones())
