from __future__ import annotations

import math
import struct
from typing import Annotated, Any

import numpy as np
import pytest
from builders import loop_stats, vehicle_info
from hypothesis import given
from hypothesis import strategies as st
from protocol_strategies import commands, events
from pydantic import Field, ValidationError

from protocol import (
    MAX_K,
    MAX_REGION_POINTS,
    AgentState,
    CkUpdate,
    ControlRequest,
    Event,
    OperatorCommand,
    Region,
    limits,
)
from protocol.keys import MAX_PEERS
from protocol.models import AgentId


def first_error(exc: pytest.ExceptionInfo[ValidationError]) -> tuple[str, str]:
    err = exc.value.errors()[0]
    return ".".join(str(p) for p in err["loc"]), err["msg"]


def ck(**overrides: Any) -> CkUpdate:
    fields: dict[str, Any] = {
        "agent": "r1",
        "seq": 0,
        "time": 0.0,
        "weight": 1.0,
        "k": 2,
        "coefficients": (1.0, 0.5, 0.25, 0.0),
    }
    fields.update(overrides)
    return CkUpdate(**fields)


VEHICLE = vehicle_info("GUIDED", detail="ok")
LOOP = loop_stats(ticks=5, jitter_ms_p99=0.5, last_tick_ms=2.0)


def state(**overrides: Any) -> AgentState:
    fields: dict[str, Any] = {
        "agent": "r1",
        "seq": 1,
        "time": 10.0,
        "role": "explorer",
        "position": (0.25, 0.5),
        "lat": 47.4,
        "lon": 8.5,
        "heading": 1.57,
        "speed": 0.01,
        "vehicle": VEHICLE,
        "loop": LOOP,
        "peers": ("r2", "r3"),
        "metric": 0.2,
        "phi_revision": 3,
        "events_known": 1,
        "command_id": None,
    }
    fields.update(overrides)
    return AgentState(**fields)


def event(**overrides: Any) -> Event:
    fields: dict[str, Any] = {
        "id": "ev1",
        "kind": "ee",
        "status": "active",
        "position": (0.5, 0.5),
        "origin": "r1",
        "time": 100.0,
        "revision": 0,
    }
    fields.update(overrides)
    return Event(**fields)


def command(**overrides: Any) -> OperatorCommand:
    fields: dict[str, Any] = {
        "id": "c1",
        "operator": "alice",
        "time": 5.0,
        "action": "set",
        "regions": (Region(polygon=((0.0, 0.0), (1.0, 0.0), (0.0, 1.0))),),
        "revision": 0,
    }
    fields.update(overrides)
    return OperatorCommand(**fields)


# -- common config --------------------------------------------------------------------


def test_models_are_frozen_and_hashable() -> None:
    msg = ck()
    with pytest.raises(ValidationError):
        msg.seq = 3  # type: ignore[misc]
    assert hash(msg) == hash(ck())
    assert len({event(), event(), event(revision=1)}) == 2


def test_extra_fields_forbidden() -> None:
    with pytest.raises(ValidationError) as exc:
        ck(extra=1)
    assert first_error(exc)[0] == "extra"


@pytest.mark.parametrize(
    ("field", "value"),
    [("seq", "1"), ("seq", 1.0), ("seq", True), ("time", "0"), ("time", True), ("agent", 7)],
)
def test_strict_types(field: str, value: object) -> None:
    with pytest.raises(ValidationError) as exc:
        ck(**{field: value})
    assert first_error(exc)[0] == field


def test_int_is_accepted_for_float_fields() -> None:
    # Other implementations may pack 0.0 as an int; pydantic's strict mode allows
    # the widening and stores a float.
    assert isinstance(ck(time=3).time, float)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda v: ck(time=v), "time"),
        (lambda v: ck(weight=v), "weight"),
        (lambda v: ck(coefficients=(1.0, v, 0.0, 0.0)), "coefficients.1"),
        (lambda v: state(position=(0.1, v)), "position.1"),
        (lambda v: state(heading=v), "heading"),
        (lambda v: state(lat=v), "lat"),
        (lambda v: state(loop=LOOP.model_dump() | {"jitter_ms_p99": v}), "loop.jitter_ms_p99"),
        (lambda v: event(sigma=(v, 0.1)), "sigma.0"),
        (lambda v: event(weight=v), "weight"),
        (lambda v: Region(points=((0.0, v),)), "points.0.1"),
        (lambda v: ControlRequest(agent="r", operator="o", time=v, action="hold"), "time"),
    ],
)
def test_non_finite_floats_rejected(build: Any, field: str, bad: float) -> None:
    with pytest.raises(ValidationError) as exc:
        build(bad)
    assert first_error(exc)[0] == field


# -- CkUpdate ---------------------------------------------------------------------------


def test_coefficient_count_must_be_k_squared() -> None:
    with pytest.raises(ValidationError) as exc:
        ck(k=10, coefficients=(0.0,) * 99)
    assert first_error(exc) == ("coefficients", "expected 100 values for k=10, got 99")


def test_bad_k_reported_once() -> None:
    with pytest.raises(ValidationError) as exc:
        ck(k=0, coefficients=())
    assert [e["loc"] for e in exc.value.errors()] == [("k",)]


@pytest.mark.parametrize("k", [0, MAX_K + 1, -1])
def test_k_range(k: int) -> None:
    with pytest.raises(ValidationError):
        ck(k=k, coefficients=(0.0,) * max(k, 0) ** 2)


def test_coefficients_are_float32_on_construction() -> None:
    msg = ck(coefficients=(0.1, 1.0, 2.0, 1e-50))
    assert msg.coefficients[0] == struct.unpack("<f", struct.pack("<f", 0.1))[0]
    assert msg.coefficients[1:] == (1.0, 2.0, 0.0)


def test_coefficient_beyond_float32_rejected() -> None:
    with pytest.raises(ValidationError) as exc:
        ck(coefficients=(1e39, 0.0, 0.0, 0.0))
    assert first_error(exc)[0] == "coefficients.0"


def test_weight_and_seq_non_negative() -> None:
    with pytest.raises(ValidationError):
        ck(weight=-1.0)
    with pytest.raises(ValidationError):
        ck(seq=-1)
    with pytest.raises(ValidationError):
        ck(seq=2**53)
    assert ck(weight=0.0).weight == 0.0


def test_array_round_trip_is_row_major() -> None:
    arr = np.arange(12.0).reshape(3, 4)[:, :3]  # non-contiguous on purpose
    msg = CkUpdate.from_array("r1", 4, 1.5, 2.0, arr)
    assert msg.k == 3
    assert msg.coefficients[:4] == (0.0, 1.0, 2.0, 4.0)
    out = msg.as_array()
    assert out.dtype == np.float64 and out.shape == (3, 3)
    np.testing.assert_array_equal(out, arr)
    out[0, 0] = 99.0  # must be a copy, the model is immutable
    assert msg.coefficients[0] == 0.0


@pytest.mark.parametrize("shape", [(3,), (2, 3), (2, 2, 2)])
def test_from_array_needs_square(shape: tuple[int, ...]) -> None:
    with pytest.raises(ValueError, match="square"):
        CkUpdate.from_array("r1", 0, 0.0, 1.0, np.zeros(shape))


def test_from_array_validates_ids() -> None:
    with pytest.raises(ValidationError):
        CkUpdate.from_array("r/1", 0, 0.0, 1.0, np.zeros((2, 2)))


# -- AgentState -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("lat", 90.5),
        ("lon", -180.5),
        ("speed", -0.1),
        ("metric", -1.0),
        ("role", "a/b"),
        ("peers", ("ok", "bad*")),
        ("command_id", "c/1"),
        ("position", (0.1,)),
        ("position", [0.1, 0.2]),
    ],
)
def test_agent_state_rejects(field: str, value: object) -> None:
    with pytest.raises(ValidationError) as exc:
        state(**{field: value})
    assert first_error(exc)[0].split(".")[0] == field


def test_agent_state_optional_fields() -> None:
    assert state(lat=None, lon=None, command_id="c1").command_id == "c1"


def test_vehicle_and_loop_limits() -> None:
    with pytest.raises(ValidationError) as exc:
        VEHICLE.model_validate(VEHICLE.model_dump() | {"detail": "x" * 201})
    assert first_error(exc)[0] == "detail"
    with pytest.raises(ValidationError):
        LOOP.model_validate(LOOP.model_dump() | {"rate_hz": 0.0})
    with pytest.raises(ValidationError):
        LOOP.model_validate(LOOP.model_dump() | {"rejected": -1})


def test_id_error_message_is_clean() -> None:
    with pytest.raises(ValidationError) as exc:
        state(agent="r{0}/x")
    assert first_error(exc) == (
        "agent",
        "agent id 'r{0}/x' contains '{'; only letters, digits, '_', '.', '-' allowed",
    )


# -- Event ------------------------------------------------------------------------------


def test_event_defaults() -> None:
    ev = event()
    assert ev.sigma == (0.01, 0.01) and ev.weight == 1.0


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("sigma", (0.0, 0.1)),
        ("sigma", (0.1, 1.5)),
        ("weight", 0.0),
        ("kind", "xx"),
        ("status", "gone"),
        ("origin", "a b"),
        ("id", "*"),
        ("revision", -1),
    ],
)
def test_event_rejects(field: str, value: object) -> None:
    with pytest.raises(ValidationError) as exc:
        event(**{field: value})
    assert first_error(exc)[0].split(".")[0] == field


def test_event_supersedes_rules() -> None:
    base = event()
    assert event(revision=1).supersedes(base)
    assert not base.supersedes(event(revision=1))
    # A stale clear must not undo a newer activation.
    assert not event(status="cleared").supersedes(event(revision=1))
    assert event(status="cleared").supersedes(base)
    assert not base.supersedes(event(status="cleared", time=0.0))
    assert event(time=101.0).supersedes(base)
    assert event(kind="ee").supersedes(event(kind="dd"))
    assert event(position=(0.5, 0.6)).supersedes(base)
    assert not event(id="other", revision=9).supersedes(base)
    assert not base.supersedes(base)


@given(events(event_id=st.just("e")), events(event_id=st.just("e")))
def test_event_tie_break_has_one_winner(a: Event, b: Event) -> None:
    if a == b:
        assert not a.supersedes(b) and not b.supersedes(a)
    else:
        assert a.supersedes(b) != b.supersedes(a)


# -- Region / OperatorCommand -------------------------------------------------------------


def test_region_needs_exactly_one_shape() -> None:
    for kwargs in ({}, {"points": ((0.0, 0.0),), "polygon": ((0.0, 0.0),) * 3}):
        with pytest.raises(ValidationError) as exc:
            Region(**kwargs)
        _, msg = first_error(exc)
        assert "points" in msg and "polygon" in msg


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"points": ()}, "points"),
        ({"polygon": ((0.0, 0.0), (1.0, 1.0))}, "polygon"),
        ({"points": ((0.0, 0.0),) * (MAX_REGION_POINTS + 1)}, "points"),
        ({"polygon": ((0.0, 0.0, 0.0),) * 3}, "polygon.0"),
    ],
)
def test_region_sizes(kwargs: dict[str, Any], field: str) -> None:
    with pytest.raises(ValidationError) as exc:
        Region(**kwargs)
    assert first_error(exc)[0] == field


def test_region_max_size_ok() -> None:
    assert Region(points=((0.5, 0.5),) * MAX_REGION_POINTS).points is not None


def test_command_regions_follow_action() -> None:
    assert command(action="clear", regions=()).regions == ()
    with pytest.raises(ValidationError) as exc:
        command(regions=())
    assert first_error(exc)[0] == "regions"
    with pytest.raises(ValidationError) as exc:
        command(action="clear")
    assert first_error(exc)[0] == "regions"


def test_command_region_error_location() -> None:
    with pytest.raises(ValidationError) as exc:
        command(regions=({"polygon": ((0.0, 0.0), (1.0, 0.0), (0.0, math.nan))},))
    assert first_error(exc)[0] == "regions.0.polygon.2.1"


def test_command_supersedes_rules() -> None:
    base = command()
    assert command(revision=1).supersedes(base)
    assert command(time=6.0).supersedes(base)
    assert command(id="c2").supersedes(base)
    assert not command(id="c0").supersedes(base)
    assert not command(operator="bob", revision=5).supersedes(base)
    assert not base.supersedes(base)


@given(commands(operator=st.just("op")), commands(operator=st.just("op")))
def test_command_tie_break_has_one_winner(a: OperatorCommand, b: OperatorCommand) -> None:
    if a == b:
        assert not a.supersedes(b) and not b.supersedes(a)
    else:
        assert a.supersedes(b) != b.supersedes(a)


def test_control_request() -> None:
    req = ControlRequest(agent="r1", operator="alice", time=1.0, action="resume")
    assert req.action == "resume"
    with pytest.raises(ValidationError):
        ControlRequest(agent="r1", operator="alice", time=1.0, action="land")  # type: ignore[arg-type]


# -- physical bounds ----------------------------------------------------------------------


def control(**overrides: Any) -> ControlRequest:
    fields: dict[str, Any] = {"agent": "r1", "operator": "op", "time": 5.0, "action": "hold"}
    fields.update(overrides)
    return ControlRequest(**fields)


_TOL = limits.POSITION_TOLERANCE
OUT_OF_BOUNDS: list[tuple[Any, str, object]] = [
    (event, "sigma", (1e-40, 0.01)),
    (event, "sigma", (0.01, limits.MIN_VARIANCE * 0.99)),
    (event, "sigma", (1.01, 0.01)),
    (event, "weight", 1e308),
    (event, "weight", limits.MAX_WEIGHT * 1.01),
    (event, "weight", limits.MIN_WEIGHT * 0.99),
    (event, "position", (0.5, 1 + 2 * _TOL)),
    (event, "position", (-2 * _TOL, 0.5)),
    (event, "time", -1.0),
    (event, "time", limits.MAX_TIME_S * 1.01),
    (event, "revision", limits.MAX_REVISION + 1),
    (command, "weight", 1e308),
    (command, "time", -0.5),
    (command, "revision", 2**63 - 1),
    (control, "time", 1e300),
    (ck, "time", -1e300),
    (ck, "weight", limits.MAX_CK_WEIGHT_S * 1.01),
    (ck, "seq", 2**63 - 1),
    (state, "seq", limits.MAX_REVISION + 1),
    (state, "position", (2.5, 0.5)),
    (state, "speed", 1e9),
    (state, "heading", 1e300),
    (state, "metric", 1e77),
]


@pytest.mark.parametrize(("build", "field", "value"), OUT_OF_BOUNDS)
def test_out_of_bounds_fields_are_rejected_naming_the_field(
    build: Any, field: str, value: object
) -> None:
    with pytest.raises(ValidationError) as exc:
        build(**{field: value})
    assert first_error(exc)[0].split(".")[0] == field


def test_command_region_points_are_bounded_like_positions() -> None:
    with pytest.raises(ValidationError):
        Region(points=((0.5, 1.5),))
    with pytest.raises(ValidationError):
        Region(polygon=((0.0, 0.0), (1e9, 0.0), (0.0, 1.0)))


def test_the_bounds_themselves_are_admitted() -> None:
    low = (limits.MIN_VARIANCE, limits.MIN_VARIANCE)
    high = (limits.MAX_VARIANCE, limits.MAX_VARIANCE)
    assert event(sigma=low, weight=limits.MIN_WEIGHT).sigma == low
    assert event(sigma=high, weight=limits.MAX_WEIGHT).weight == limits.MAX_WEIGHT
    assert event(position=(-_TOL, 1 + _TOL), time=limits.MAX_TIME_S).position == (-_TOL, 1 + _TOL)
    assert event(revision=limits.MAX_REVISION).revision == limits.MAX_REVISION
    assert ck(seq=limits.MAX_REVISION, weight=limits.MAX_CK_WEIGHT_S).seq == limits.MAX_REVISION
    assert state(position=(-1.0, 2.0)).position == (-1.0, 2.0)
    assert control(time=0.0).time == 0.0
    # The variance bounds are the physical ones the docstrings state.
    assert pytest.approx((limits.GRID_CELL / 10) ** 2) == limits.MIN_VARIANCE
    assert pytest.approx(limits.WORKSPACE_SIZE**2) == limits.MAX_VARIANCE


# -- a state's peer ids: the fast path must give what the full validation gives ----------


class _StateAsBefore(AgentState):
    """`AgentState` with its peer ids validated as before their fast path (round 4)."""

    peers: Annotated[tuple[AgentId, ...], Field(max_length=MAX_PEERS)]


def _outcome(model: type[AgentState], value: object) -> object:
    """The dump of what is taken, or the first error as `protocol.codec` reports it (its
    path with the index of an id from the error's context, its message and type)."""
    fields = state().model_dump() | {"peers": value}
    try:
        return model.model_validate(fields).model_dump()
    except ValidationError as exc:
        first = exc.errors(include_url=False)[0]
        loc = first["loc"]
        if first["type"] == "invalid_id" and "index" in first.get("ctx", {}):
            loc = (*loc, first["ctx"]["index"])
        return loc, first["msg"], first["type"]


_ID_PIECES = st.sampled_from(
    [
        *("a1", "r-2", "x.y_z", "", "/", "a/b", "a//b", "-a", "a\n", "é", "\u0661"),
        *("a" * 64, "a" * 65, "*", "a b", "ok/", "/ok"),
    ]
)


@given(st.lists(_ID_PIECES, max_size=8).map(tuple))
def test_peer_ids_are_refused_and_taken_exactly_as_before(value: tuple[str, ...]) -> None:
    assert _outcome(AgentState, value) == _outcome(_StateAsBefore, value)


@pytest.mark.parametrize(
    "value",
    [
        ("a1", "a/b"),
        ("a1/a2",),
        ("a1", ""),
        tuple(f"a{i}" for i in range(MAX_PEERS + 1)),
        tuple(f"a{i}" for i in range(MAX_PEERS)),
        ["a1", "a2"],
        ("a1", 2),
        (),
    ],
)
def test_peer_ids_edge_cases_as_before(value: object) -> None:
    assert _outcome(AgentState, value) == _outcome(_StateAsBefore, value)
