from __future__ import annotations

import contextlib
import math
import pickle
import struct
import tracemalloc
from typing import Any

import msgpack
import numpy as np
import pytest
from builders import agent_state, envelope, loop_stats, pack, vehicle_info
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from protocol_strategies import (
    agent_states,
    ck_updates,
    commands,
    controls,
    events,
    messages,
    unit_points,
)

from protocol import (
    MAX_MESSAGE_BYTES,
    SCHEMA_VERSION,
    TAGS,
    CkUpdate,
    ControlRequest,
    DecodeError,
    EncodeError,
    Event,
    Message,
    OperatorCommand,
    Region,
    Zone,
    decode,
    encode,
    limits,
    reason_code,
)

CK = CkUpdate.from_array("r1", 7, 12.5, 3.0, np.linspace(-1, 1, 100).reshape(10, 10))
STATE = agent_state(
    "r1",
    time=10.0,
    position=(0.25, 0.5),
    lat=47.4,
    heading=1.57,
    speed=0.01,
    vehicle=vehicle_info("GUIDED", detail="ok"),
    loop=loop_stats(ticks=5, jitter_ms_p99=0.5, last_tick_ms=2.0),
    peers=("r2", "r3"),
    metric=0.2,
    phi_revision=3,
    events_known=1,
    command_id="c1",
)
EVENT = Event(
    id="ev1", kind="dd", status="active", position=(0.9, 0.1), origin="r2", time=3.0, revision=2
)
COMMAND = OperatorCommand(
    id="c1",
    operator="alice",
    time=5.0,
    action="set",
    regions=(
        Region(polygon=((0.0, 0.0), (1.0, 0.0), (0.5, 0.6))),
        Region(points=((0.1, 0.2), (0.3, 0.4))),
    ),
    revision=1,
)
CONTROL = ControlRequest(agent="r1", operator="alice", time=8.0, action="resume")
ZONE = Zone(
    id="pond",
    polygon=((0.2, 0.2), (0.4, 0.2), (0.3, 0.4)),
    status="active",
    operator="alice",
    time=9.0,
    revision=1,
)
EXAMPLES: list[Message] = [CK, STATE, EVENT, COMMAND, CONTROL, ZONE]


def with_body(msg: Message, **changes: Any) -> bytes:
    env = envelope(msg)
    for key, value in changes.items():
        if value is DROP:
            del env["b"][key]
        else:
            env["b"][key] = value
    return pack(env)


DROP = object()


def rejects(data: bytes, field: str, code: str | None = None, **kwargs: Any) -> DecodeError:
    with pytest.raises(DecodeError) as info:
        decode(data, **kwargs)
    err = info.value
    assert err.field == field, str(err)
    if code is not None:
        assert reason_code(err) == code, str(err)
    return err


# -- round trips ----------------------------------------------------------------------


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_examples_round_trip(msg: Message) -> None:
    data = encode(msg)
    assert decode(data) == msg
    assert decode(data, type(msg)) == msg
    assert decode(bytearray(data)) == msg
    assert decode(memoryview(data)) == msg


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(messages())
def test_round_trip(msg: Message) -> None:
    data = encode(msg)
    out = decode(data, type(msg))
    assert out == msg
    assert type(out) is type(msg)


@pytest.mark.parametrize("k", [31, 32])
def test_round_trip_large_k(k: int) -> None:
    rng = np.random.default_rng(k)
    arr = rng.normal(scale=1e3, size=(k, k))
    # Extremes of float32: largest finite, smallest subnormal, signed zero.
    arr[0, :4] = [3.4028234663852886e38, -3.4028234663852886e38, 1.401298464324817e-45, -0.0]
    msg = CkUpdate.from_array(
        "r1", limits.MAX_REVISION, limits.MAX_TIME_S, limits.MAX_CK_WEIGHT_S, arr
    )
    assert decode(encode(msg)) == msg
    assert len(encode(msg)) < 4 * k * k + 120


@settings(max_examples=40, deadline=None)
@given(ck_updates(min_k=10, max_k=10))
def test_ck_k10_size(msg: CkUpdate) -> None:
    # The budget assumes realistic agent ids; a 64-character id with a 64-bit seq
    # would reach about 535 bytes.
    msg = msg.model_copy(update={"agent": msg.agent[:16]})
    data = encode(msg)
    assert len(data) <= 520
    assert envelope(msg)["b"]["c"] == struct.pack("<100f", *msg.coefficients)


def test_ck_wire_layout() -> None:
    env = envelope(CK)
    assert env["v"] == SCHEMA_VERSION and env["t"] == "ck"
    assert set(env["b"]) == {"agent", "seq", "time", "weight", "k", "c", "plan", "plan_dt"}
    assert len(env["b"]["c"]) == 400
    assert len(encode(CK)) <= 520


def test_tags() -> None:
    assert [envelope(m)["t"] for m in EXAMPLES] == ["ck", "state", "event", "cmd", "ctl", "zone"]
    assert set(TAGS.values()) == {"ck", "state", "event", "cmd", "ctl", "zone"}


def test_region_points_travel_as_float64() -> None:
    regions = envelope(COMMAND)["b"]["regions"]
    assert regions[1] == {"points": struct.pack("<4d", 0.1, 0.2, 0.3, 0.4)}
    assert "points" not in regions[0]


def test_bounds_accept_inside_margin() -> None:
    inside = STATE.model_copy(update={"position": (-0.05, 0.65)})
    assert decode(encode(inside), bounds=(1.0, 0.6)) == inside
    # The other two edges are in too (`test_positions_out_of_bounds` has each axis just out,
    # against its own length).
    corner = STATE.model_copy(update={"position": (1.05, -0.05)})
    assert decode(encode(corner), bounds=(1.0, 0.6)) == corner


@given(
    st.one_of(
        agent_states(position=unit_points),
        events(position=unit_points),
        commands(point=unit_points),
        controls,
        ck_updates(max_k=4),
    )
)
def test_in_bounds_messages_pass_bounds(msg: Message) -> None:
    assert decode(encode(msg), bounds=(1.0, 1.0), margin=0.0) == msg


# -- encoding limits --------------------------------------------------------------------


def test_encode_refuses_oversized() -> None:
    big = OperatorCommand(
        id="c",
        operator="o",
        time=0.0,
        action="set",
        regions=(Region(points=((0.5, 0.5),) * 4096),),
        revision=0,
    )
    with pytest.raises(EncodeError, match="over the 65536-byte limit"):
        encode(big)


def test_encode_rejects_non_messages() -> None:
    with pytest.raises(TypeError):
        encode(Region(points=((0.0, 0.0),)))  # type: ignore[arg-type]


# -- hostile input: bytes ---------------------------------------------------------------


@settings(max_examples=300)
@given(st.binary(max_size=600))
def test_random_bytes_only_raise_decode_error(data: bytes) -> None:
    with contextlib.suppress(DecodeError):
        decode(data)


@settings(max_examples=200)
@given(st.sampled_from(EXAMPLES), st.data())
def test_corrupted_messages_only_raise_decode_error(msg: Message, data: st.DataObject) -> None:
    raw = bytearray(encode(msg))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] = data.draw(st.integers(0, 255))
    try:
        out = decode(bytes(raw))
    except DecodeError:
        return
    assert type(out) in TAGS


@pytest.mark.parametrize("msg", EXAMPLES, ids=lambda m: type(m).__name__)
def test_every_prefix_is_rejected(msg: Message) -> None:
    data = encode(msg)
    for n in range(len(data)):
        with pytest.raises(DecodeError) as info:
            decode(data[:n])
        assert info.value.field == "message"
        assert reason_code(info.value) == "msgpack"


def test_trailing_garbage() -> None:
    rejects(encode(EVENT) + b"\x00", "message", "msgpack")


def test_oversized_payload() -> None:
    data = encode(EVENT) + b"\x00" * MAX_MESSAGE_BYTES
    err = rejects(data, "message", "size")
    assert "over limit" in err.reason
    # The limit is checked before anything is parsed.
    rejects(b"\xc1" * (MAX_MESSAGE_BYTES + 1), "message", "size")


@pytest.mark.parametrize(
    "data",
    [
        pack(msgpack.ExtType(1, b"x")),
        pack({"v": 1, "t": "ev", "b": msgpack.ExtType(5, b"")}),
        b"\xc7\x00\x05",  # zero-length ext slips past max_ext_len
        pack(msgpack.Timestamp(1, 0)),
        b"\xc1",
        b"",
    ],
)
def test_ext_and_invalid_msgpack(data: bytes) -> None:
    rejects(data, "message", "msgpack")


@pytest.mark.parametrize(
    "data",
    [
        b"\xdd\xff\xff\xff\xff",  # array claiming 4G elements
        b"\xdf\xff\xff\xff\xff",  # map claiming 4G entries
        b"\xdb\xff\xff\xff\xff",  # str claiming 4 GiB
        b"\xc6\xff\xff\xff\xff",  # bin claiming 4 GiB
        pack(list(range(10_000))),
        pack({"v": 1, "t": "state", "b": {str(i): i for i in range(100)}}),
        b"\x91" * 5000,  # deep nesting
    ],
)
def test_huge_structures(data: bytes) -> None:
    rejects(data, "message", "msgpack")


def test_huge_peer_list() -> None:
    rejects(with_body(STATE, peers=[f"p{i}" for i in range(5000)]), "message", "msgpack")


def test_nested_headers_cannot_amplify_memory() -> None:
    # msgpack pre-allocates arrays from their headers; a message made only of
    # headers claiming the maximum length is the worst case.
    data = b"\xdc\x01\x00" * (MAX_MESSAGE_BYTES // 3)
    tracemalloc.start()
    try:
        with pytest.raises(DecodeError):
            decode(data)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 8 * 1024 * 1024


# -- hostile input: envelope ------------------------------------------------------------


@pytest.mark.parametrize(
    ("obj", "field", "code"),
    [
        ([1, "ck", {}], "message", "envelope"),
        (5, "message", "envelope"),
        ({"t": "ck", "b": {}}, "v", "envelope"),
        ({"v": 1, "b": {}}, "t", "envelope"),
        ({"v": 1, "t": "ck"}, "b", "envelope"),
        ({"v": 1, "t": "ck", "b": {}, "x": 0}, "message", "envelope"),
        ({"v": 1, "t": "ck", "b": [1, 2]}, "b", "envelope"),
        ({"v": 1, "t": "ck", "b": {b"agent": "r1"}}, "b", "envelope"),
        ({"v": "1", "t": "ck", "b": {}}, "v", "version"),
        ({"v": True, "t": "ck", "b": {}}, "v", "version"),
        ({"v": 1.0, "t": "ck", "b": {}}, "v", "version"),
        ({"v": 0, "t": "ck", "b": {}}, "v", "version"),
        ({"v": 1, "t": "pose", "b": {}}, "t", "type"),
        ({"v": 1, "t": 3, "b": {}}, "t", "type"),
        ({"v": 1, "t": b"ck", "b": {}}, "t", "type"),
    ],
)
def test_bad_envelopes(obj: object, field: str, code: str) -> None:
    rejects(pack(obj), field, code)


def test_map_with_int_keys() -> None:
    rejects(pack({1: 1}), "message", "msgpack")


def test_future_schema_version() -> None:
    env = envelope(EVENT)
    env["v"] = 2
    err = rejects(pack(env), "v", "version")
    assert str(err) == "v: unsupported schema version 2 (this build speaks 1)"


def test_unexpected_type() -> None:
    err = rejects(encode(EVENT), "t", "type", expected=CkUpdate)
    assert str(err) == "t: expected 'ck', got 'event'"
    assert decode(encode(EVENT), Event) == EVENT


def test_body_of_another_type() -> None:
    env = envelope(EVENT)
    env["t"] = "ctl"
    rejects(pack(env), "agent", "field:agent")


# -- hostile input: fields --------------------------------------------------------------


def test_coefficient_count_mismatch() -> None:
    c = envelope(CK)["b"]["c"]
    err = rejects(with_body(CK, c=c[:-4]), "coefficients", "field:coefficients")
    assert str(err) == "coefficients: expected 100 values for k=10, got 99"


@pytest.mark.parametrize(
    "c", [b"\x00" * 399, (0.0,) * 100, "x" * 400, None], ids=["ragged", "array", "str", "nil"]
)
def test_coefficients_must_be_float32_bytes(c: object) -> None:
    rejects(with_body(CK, c=c), "coefficients", "field:coefficients")


def test_coefficients_only_travel_packed() -> None:
    rejects(with_body(CK, coefficients=(0.0,) * 100), "coefficients")
    rejects(with_body(CK, c=DROP), "coefficients")


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_coefficient(bad: float) -> None:
    c = struct.pack("<100f", *([0.5] * 57 + [bad] + [0.5] * 42))
    err = rejects(with_body(CK, c=c), "coefficients.57", "field:coefficients")
    assert "finite" in err.reason


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize(
    ("msg", "field", "value"),
    [
        (CK, "time", None),
        (CK, "weight", None),
        (STATE, "time", None),
        (STATE, "heading", None),
        (STATE, "speed", None),
        (STATE, "metric", None),
        (STATE, "lat", None),
        (STATE, "position.0", lambda v: (v, 0.5)),
        (STATE, "loop.rate_hz", lambda v: STATE.loop.model_dump() | {"rate_hz": v}),
        (EVENT, "position.1", lambda v: (0.5, v)),
        (EVENT, "sigma.0", lambda v: (v, 0.01)),
        (EVENT, "weight", None),
        (COMMAND, "time", None),
        (COMMAND, "weight", None),
        (CONTROL, "time", None),
    ],
)
def test_non_finite_fields(msg: Message, field: str, value: Any, bad: float) -> None:
    top = field.split(".")[0]
    data = with_body(msg, **{top: value(bad) if value else bad})
    code = "field:" + ".".join(p for p in field.split(".") if not p.isdigit())
    err = rejects(data, field, code)
    # Range checks may fire before the finiteness check; either names the field.
    assert "finite" in err.reason or "less than" in err.reason or "greater" in err.reason


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_region_point(bad: float) -> None:
    poly = struct.pack("<6d", 0.0, 0.0, 1.0, 0.0, bad, 0.5)
    env = envelope(COMMAND)
    env["b"]["regions"][0] = {"polygon": poly}
    rejects(pack(env), "regions.0.polygon.2.0", "field:regions.polygon")


@pytest.mark.parametrize(
    ("msg", "field", "value"),
    [
        (CK, "seq", "1"),
        (CK, "seq", 1.5),
        (CK, "seq", True),
        (CK, "seq", -1),
        (CK, "seq", 2**64 - 1),
        (CK, "k", 0),
        (CK, "k", 33),
        (CK, "agent", 5),
        (CK, "time", "now"),
        (CK, "weight", -1.0),
        (STATE, "position", (0.1, 0.2, 0.3)),
        (STATE, "position", {"x": 0.1}),
        (STATE, "vehicle", "GUIDED"),
        (STATE, "peers", "r2,r3"),
        (STATE, "lat", 91.0),
        (STATE, "role", "a/b"),
        (STATE, "command_id", 7),
        (EVENT, "kind", "zz"),
        (EVENT, "status", b"active"),
        (EVENT, "revision", None),
        (COMMAND, "regions", "all"),
        (COMMAND, "action", "nuke"),
        (CONTROL, "action", "land"),
    ],
)
def test_wrong_types_and_values(msg: Message, field: str, value: object) -> None:
    err = rejects(with_body(msg, **{field: value}), field.split(".")[0])
    assert reason_code(err) == f"field:{field}"


@pytest.mark.parametrize("field", ["agent", "seq", "time", "weight", "k"])
def test_missing_ck_fields(field: str) -> None:
    err = rejects(with_body(CK, **{field: DROP}), field)
    assert err.reason == "Field required"


def test_unknown_body_field() -> None:
    err = rejects(with_body(EVENT, colour="red"), "colour", "field:*")
    assert "Extra" in err.reason
    long_name = "x" * 10_000
    err = rejects(with_body(EVENT, **{long_name: 1}), "x" * 61 + "...", "field:*")
    env = envelope(EVENT)
    env[long_name] = 1
    err = rejects(pack(env), "message", "envelope")
    assert len(str(err)) < 100


def test_nested_unknown_field_and_wrong_type() -> None:
    vehicle = STATE.vehicle.model_dump() | {"armed": 1}
    rejects(with_body(STATE, vehicle=vehicle), "vehicle.armed", "field:vehicle.armed")
    loop = STATE.loop.model_dump() | {b"rate_hz": 1.0}
    rejects(with_body(STATE, loop=loop), "loop.b'rate_hz'", "field:loop.*")


@pytest.mark.parametrize(
    ("msg", "field", "value"),
    [
        (CK, "agent", "r1/ck"),
        (CK, "agent", "*"),
        (CK, "agent", "**"),
        (STATE, "agent", "a$b"),
        (STATE, "peers", ("ok", "x/y")),
        (EVENT, "id", "e/../x"),
        (EVENT, "origin", "#"),
        (COMMAND, "operator", "al ice"),
        (COMMAND, "id", ""),
        (CONTROL, "agent", "r1?x"),
        (CONTROL, "operator", "a" * 65),
    ],
)
def test_bad_ids(msg: Message, field: str, value: object) -> None:
    err = rejects(with_body(msg, **{field: value}), field if field != "peers" else "peers.1")
    assert " id " in err.reason


def test_huge_integer() -> None:
    rejects(with_body(STATE, ticks=2**64 - 1), "ticks", "field:*")  # not a state field
    loop = STATE.loop.model_dump() | {"ticks": 2**64 - 1}
    rejects(with_body(STATE, loop=loop), "loop.ticks", "field:loop.ticks")


# -- regions on the wire ----------------------------------------------------------------


def region_body(*regions: object, action: str = "set") -> bytes:
    env = envelope(COMMAND)
    env["b"]["regions"] = list(regions)
    env["b"]["action"] = action
    return pack(env)


TRIANGLE = struct.pack("<6d", 0.0, 0.0, 1.0, 0.0, 0.5, 0.5)


@pytest.mark.parametrize(
    ("regions", "field"),
    [
        (({"polygon": ((0.0, 0.0), (1.0, 0.0), (0.5, 0.5))},), "regions.0.polygon"),
        (({"points": TRIANGLE[:-1]},), "regions.0.points"),
        (({"points": TRIANGLE}, {"polygon": TRIANGLE[:32]}), "regions.1.polygon"),
        (({"points": b""},), "regions.0.points"),
        (({},), "regions.0"),
        (({"points": None, "polygon": None},), "regions.0"),
        (({"points": TRIANGLE, "polygon": TRIANGLE},), "regions.0"),
        (({"polygon": TRIANGLE, "holes": TRIANGLE},), "regions.0.holes"),
        (({b"polygon": TRIANGLE},), "regions.0.b'polygon'"),
        (("triangle",), "regions.0"),
        ((), "regions"),
        (tuple({"points": TRIANGLE} for _ in range(65)), "regions"),
    ],
)
def test_bad_regions(regions: tuple[object, ...], field: str) -> None:
    err = rejects(region_body(*regions), field)
    if field == "regions.0" and regions[0] != "triangle":
        assert "exactly one of points or polygon" in err.reason


def test_clear_with_regions() -> None:
    rejects(region_body({"points": TRIANGLE}, action="clear"), "regions")


def test_nil_shape_is_accepted() -> None:
    cmd = decode(region_body({"points": None, "polygon": TRIANGLE}), OperatorCommand)
    assert cmd.regions[0].polygon == ((0.0, 0.0), (1.0, 0.0), (0.5, 0.5))


# -- bounds -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("msg", "field"),
    [
        (STATE.model_copy(update={"position": (1.06, 0.3)}), "position"),
        (STATE.model_copy(update={"position": (-0.051, 0.3)}), "position"),
        (STATE.model_copy(update={"position": (0.3, -0.051)}), "position"),
        (STATE.model_copy(update={"position": (0.3, 0.651)}), "position"),
        (EVENT.model_copy(update={"position": (0.3, 0.7)}), "position"),
    ],
)
def test_positions_out_of_bounds(msg: Message, field: str) -> None:
    err = rejects(encode(msg), field, "bounds", bounds=(1.0, 0.6))
    assert "outside workspace" in err.reason
    assert decode(encode(msg)) == msg  # bounds are opt-in


def test_region_vertex_out_of_bounds() -> None:
    poly = ((0.0, 0.0), (1.0, 0.0), (0.5, 0.5), (0.5, 0.7))
    cmd = COMMAND.model_copy(
        update={"regions": (Region(points=((0.1, 0.1),)), Region(polygon=poly))}
    )
    err = rejects(encode(cmd), "regions.1.polygon.3", "bounds", bounds=(1.0, 0.6))
    assert str(err).startswith("regions.1.polygon.3: y=0.7 outside workspace")
    assert decode(encode(cmd), bounds=(1.0, 0.6), margin=0.1) == cmd


def test_region_point_out_of_bounds() -> None:
    cmd = COMMAND.model_copy(update={"regions": (Region(points=((0.1, 0.1), (0.2, 0.9))),)})
    rejects(encode(cmd), "regions.0.points.1", "bounds", bounds=(1.0, 0.6))


@pytest.mark.parametrize(
    "kwargs",
    [
        {"bounds": (0.0, 1.0)},
        {"bounds": (1.0, math.nan)},
        {"bounds": (1.0,)},
        {"bounds": (1.0, 1.0), "margin": -0.1},
        {"bounds": (1.0, 1.0), "margin": math.inf},
    ],
)
def test_bad_bounds_arguments(kwargs: dict[str, Any]) -> None:
    with pytest.raises(ValueError) as info:
        decode(encode(STATE), **kwargs)
    assert not isinstance(info.value, DecodeError)


def test_bad_bounds_are_refused_after_good_ones_were_remembered() -> None:
    # Good bounds are checked once (`_CHECKED_BOUNDS`); that must never let bad ones through.
    assert decode(encode(STATE), bounds=(1.0, 1.0)) == STATE
    assert decode(encode(STATE), bounds=(1.0, 1.0)) == STATE
    for kwargs in (
        {"bounds": (1.0, math.nan)},
        {"bounds": (1.0, 1.0), "margin": math.nan},
        {"bounds": (1.0, 1.0), "margin": -0.1},
        {"bounds": [1.0, -1.0]},
    ):
        for _ in range(2):
            with pytest.raises(ValueError) as info:
                decode(encode(STATE), **kwargs)  # type: ignore[arg-type]
            assert not isinstance(info.value, DecodeError)
    # Equal bounds given as a list or as ints are still checked, and still accepted.
    assert decode(encode(STATE), bounds=[1.0, 1.0]) == STATE  # type: ignore[arg-type]
    assert decode(encode(STATE), bounds=(1, 1), margin=0) == STATE


def test_body_keys_must_be_strings() -> None:
    env = envelope(STATE)
    env["b"][b"agent"] = env["b"].pop("agent")
    rejects(pack(env), "b", "envelope")


def test_bad_arguments_are_programming_errors() -> None:
    with pytest.raises(TypeError):
        decode("not bytes")  # type: ignore[call-overload]
    with pytest.raises(TypeError):
        decode(encode(STATE), Region)  # type: ignore[type-var]


# -- DecodeError / reason codes ---------------------------------------------------------


def test_decode_error_shape() -> None:
    err = DecodeError("coefficients", "expected 100 values for k=10, got 99")
    assert isinstance(err, ValueError)
    assert str(err) == "coefficients: expected 100 values for k=10, got 99"
    assert reason_code(err) == "field:coefficients"
    assert reason_code(DecodeError("regions.0.polygon.3", "x")) == "field:regions.polygon"
    again = pickle.loads(pickle.dumps(DecodeError("v", "bad", "version")))
    assert (again.field, again.reason, reason_code(again)) == ("v", "bad", "version")


def test_reason_codes_are_few() -> None:
    samples = [
        b"\x00" * (MAX_MESSAGE_BYTES + 1),
        b"\xc1",
        pack([]),
        pack({"v": 9, "t": "ck", "b": {}}),
        pack({"v": 1, "t": "??", "b": {}}),
        with_body(EVENT, weight=-1.0),
        encode(EVENT.model_copy(update={"position": (0.9, 0.9)})),
    ]
    codes = []
    for data in samples:
        with pytest.raises(DecodeError) as info:
            decode(data, bounds=(1.0, 0.6))
        codes.append(reason_code(info.value))
    assert codes == ["size", "msgpack", "envelope", "version", "type", "field:weight", "bounds"]


def test_coefficients_from_the_wire_are_the_float32_values_a_model_rounds_to() -> None:
    # Decoding skips the model's second rounding (`FROM_FLOAT32`): the values must still be
    # exactly what building the model from them rounds to, and to_float32(x) is x for them.
    rng = np.random.default_rng(11)
    values = tuple(float(v) for v in rng.normal(0.0, 1e3, 100))
    sent = CkUpdate(agent="r1", seq=1, time=5.0, weight=2.0, k=10, coefficients=values)
    got = decode(encode(sent), CkUpdate)
    assert got == sent
    assert [struct.pack("<d", v) for v in got.coefficients] == [
        struct.pack("<d", v) for v in sent.coefficients
    ]
    assert got.coefficients != values  # the model did round the float64 values it was given
    rebuilt = CkUpdate.model_validate(
        {**sent.model_dump(), "coefficients": got.coefficients}, strict=True
    )
    assert rebuilt.coefficients == got.coefficients
