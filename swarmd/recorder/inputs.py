"""How the core's inputs and effects are written and read back: the one module that knows
the input classes (`swarmd.inputs`) and the effect classes (`swarmd.effects`).

Inputs, each with its sequence number ``seq`` (one counter over all input channels):

* ``/swarmd/in/received``: bytes from the bus exactly as they reached the core, a msgpack
  array ``[seq, now, via, key, payload]`` (nothing decoded: replay runs the robot's own
  admission on the same bytes, hostile ones included);
* ``/swarmd/in/link``: a liveliness change, msgpack ``[seq, now, key, alive]``;
* ``/swarmd/in/tick``: JSON ``{"seq", "input"}`` with the vehicle state and loop stats.

Results: a tick's go to ``/swarmd/out/tick`` (``{"seq", "output", "effects"}``: what the
tick decided, and its effects other than the Drive and Publish that `output` holds); any
other input's non-empty effects to ``/swarmd/out/effects`` (``{"seq", "effects"}``). An
input whose effects are empty writes no result; replay expects none where none was written.
Each effect is a JSON object with a ``type``; equal effects give equal objects, floats bit
for bit.
"""

from __future__ import annotations

import base64
import dataclasses
from dataclasses import dataclass
from typing import Any, assert_never

import msgpack
from pydantic import ConfigDict, Field, TypeAdapter, with_config
from typing_extensions import TypedDict

from protocol.models import Event, OperatorCommand, Zone
from swarmd.core import TickOutput
from swarmd.effects import (
    Control,
    Drive,
    Effect,
    Fetch,
    Log,
    Persist,
    Publish,
    Rejected,
    Relay,
    Reply,
)
from swarmd.inputs import CoreInput, LinkChange, Received, Tick
from swarmd.recorder.records import Record


class TickIn(Record):
    seq: int
    input: Tick


class TickOut(Record):
    seq: int
    output: TickOutput
    effects: list[dict[str, Any]] = Field(default_factory=list)


@with_config(ConfigDict(ser_json_inf_nan="constants"))
class _TickInFields(TypedDict):
    seq: int
    input: Tick


@with_config(ConfigDict(ser_json_inf_nan="constants"))
class _TickOutFields(TypedDict):
    seq: int
    output: TickOutput
    effects: list[dict[str, Any]]


_TICK_IN_JSON = TypeAdapter(_TickInFields)
_TICK_OUT_JSON = TypeAdapter(_TickOutFields)
"""`TickIn` and `TickOut` as JSON without the model built first (`model_construct` is
Python, per tick): the same serializers of the same fields, so the same bytes
(tests/swarmd/test_recorder_json.py). The config reaches the dataclasses inside (a NaN in
the vehicle's state or the tick's output is a NaN, as in the models), not a float or an
`Any` of the TypedDict itself (there a NaN would be a null): so no float field of its own,
and `_TICK_OUT_JSON` only for a tick with no other effects (the effects are `Any`)."""


class EffectsOut(Record):
    seq: int
    effects: list[dict[str, Any]]


TOPIC_TICK_IN = "/swarmd/in/tick"
TOPIC_RECEIVED = "/swarmd/in/received"
TOPIC_LINK = "/swarmd/in/link"
TOPIC_TICK_OUT = "/swarmd/out/tick"
TOPIC_EFFECTS = "/swarmd/out/effects"

MSGPACK = "msgpack"

INPUT_RECORDS: dict[str, type[Record]] = {TOPIC_TICK_IN: TickIn}
"""JSON input channel -> its record model (for the channels' JSON Schemas)."""

BINARY_INPUTS: dict[str, str] = {TOPIC_RECEIVED: MSGPACK, TOPIC_LINK: MSGPACK}
"""Input channels that are not JSON -> their MCAP message encoding (no schema)."""

TOPIC_RECEIVED_BATCH = "/swarmd/in/received_batch"
"""Since ``swarmd-mcap/3``: a tick's ``/swarmd/in/received`` records in one MCAP message, a
msgpack array of ``[log_time, sequence, record]`` (`encode_batch`), so the MCAP writer's
per-message cost is paid once per tick, not once per peer message (issue #17)."""

BATCHED_TOPICS: dict[str, str] = {TOPIC_RECEIVED_BATCH: TOPIC_RECEIVED}
"""Batch channel -> the channel of the records it holds (the reader splits batches)."""

RESULT_RECORDS: dict[str, type[Record]] = {TOPIC_TICK_OUT: TickOut, TOPIC_EFFECTS: EffectsOut}
"""Result channel -> its record model."""

BOOK_RESULT_TOPICS = frozenset({TOPIC_EFFECTS})
"""The result channels that can hold events and commands the core admitted."""

_VIAS = ("put", "reply", "query", "local")


@dataclass(frozen=True)
class TickFacts:
    """What the recorder writes beside a tick's result: phi, the timing, the GNSS fix."""

    phi_changed: bool
    wall_time: float
    lat: float | None
    lon: float | None
    heading: float
    """Radians, counter-clockwise from east (the core's convention)."""


def input_topic(item: CoreInput) -> str:
    match item:
        case Received():
            return TOPIC_RECEIVED
        case LinkChange():
            return TOPIC_LINK
        case Tick():
            return TOPIC_TICK_IN
        case _:
            assert_never(item)


def is_input_topic(topic: str) -> bool:
    return topic in INPUT_RECORDS or topic in BINARY_INPUTS


def encode_input(seq: int, item: CoreInput) -> bytes:
    """The record of input number `seq` (floats round-trip bit for bit)."""
    data: bytes
    match item:
        case Received(key, payload, now, via):
            data = msgpack.packb([seq, now, via, key, payload], use_bin_type=True)
        case LinkChange(key, alive, now):
            data = msgpack.packb([seq, now, key, alive], use_bin_type=True)
        case Tick():
            # `TickIn.model_construct(seq=seq, input=item).model_dump_json().encode()`
            data = _TICK_IN_JSON.dump_json({"seq": seq, "input": item})
        case _:
            assert_never(item)
    return data


def encode_received(seq: int, item: Received, packer: msgpack.Packer | None = None) -> bytes:
    """`encode_input` of a Received, the same bytes, through `packer` when given (a Packer
    made with ``use_bin_type=True``, reused: cheaper than a new one per message)."""
    fields = [seq, item.now, item.via, item.key, item.payload]
    if packer is None:
        return msgpack.packb(fields, use_bin_type=True)
    data: bytes = packer.pack(fields)
    return data


def decode_input(topic: str, data: bytes) -> tuple[int, CoreInput]:
    """(seq, input) from a recorded input message.

    Raises:
        KeyError: `topic` is not an input channel.
        ValueError: `data` is not a valid record for it.
    """
    if topic == TOPIC_TICK_IN:
        record = TickIn.model_validate_json(data)
        return record.seq, record.input
    if topic not in BINARY_INPUTS:
        raise KeyError(topic)
    try:
        fields = msgpack.unpackb(data, raw=False)
    except Exception as err:  # msgpack raises several types, none of them ValueError-only
        raise ValueError(f"not msgpack: {err}") from None
    if topic == TOPIC_RECEIVED:
        if (
            isinstance(fields, list)
            and len(fields) == 5
            and type(fields[0]) is int
            and type(fields[1]) is float
            and fields[2] in _VIAS
            and isinstance(fields[3], str)
            and isinstance(fields[4], bytes)
        ):
            seq, now, via, key, payload = fields
            return seq, Received(key, payload, now, via)
        raise ValueError("not a [seq, now, via, key, payload] record")
    if (
        isinstance(fields, list)
        and len(fields) == 4
        and type(fields[0]) is int
        and type(fields[1]) is float
        and isinstance(fields[2], str)
        and isinstance(fields[3], bool)
    ):
        seq, now, key, alive = fields
        return seq, LinkChange(key, alive, now)
    raise ValueError("not a [seq, now, key, alive] record")


def encode_batch(
    records: list[tuple[int, int, bytes]], packer: msgpack.Packer | None = None
) -> bytes:
    """One batch message from (log_time, sequence, record) triples, in the order written;
    through `packer` when given, as for `encode_received` (the same bytes)."""
    if packer is None:
        return msgpack.packb(records, use_bin_type=True)
    data: bytes = packer.pack(records)
    return data


def decode_batch(data: bytes) -> list[tuple[int, int, bytes]]:
    """The (log_time, sequence, record) triples of a batch message (`encode_batch`).

    Raises:
        ValueError: `data` is not a msgpack array of [int, int, bytes] triples.
    """
    try:
        items = msgpack.unpackb(data, raw=False)
    except Exception as err:  # msgpack raises several types, none of them ValueError-only
        raise ValueError(f"not msgpack: {err}") from None
    if not isinstance(items, list):
        raise ValueError("a batch is not an array")
    out: list[tuple[int, int, bytes]] = []
    for item in items:
        if not (
            isinstance(item, list)
            and len(item) == 3
            and type(item[0]) is int
            and type(item[1]) is int
            and isinstance(item[2], bytes)
        ):
            raise ValueError("a batch item is not a [log_time, sequence, record] triple")
        out.append((item[0], item[1], item[2]))
    return out


def is_tick(item: CoreInput) -> bool:
    return isinstance(item, Tick)


def rejected_only(item: CoreInput, effects: list[Effect]) -> str | None:
    """The reason, when a received input was only rejected (it changed nothing)."""
    if isinstance(item, Tick) or not effects:
        return None
    if not all(isinstance(e, Rejected) for e in effects):
        return None
    first = effects[0]
    return first.reason if isinstance(first, Rejected) else None


def result_topic(item: CoreInput, effects: list[Effect]) -> str | None:
    """The channel the result of feeding `item` goes to; None: nothing to write."""
    if isinstance(item, Tick):
        return TOPIC_TICK_OUT
    return TOPIC_EFFECTS if effects else None


def encode_result(
    seq: int, item: CoreInput, effects: list[Effect], output: TickOutput | None
) -> bytes:
    """The JSON record of what feeding input `seq` returned (`output`: the tick's)."""
    record: Record
    if isinstance(item, Tick):
        if output is None:
            raise ValueError(f"tick {seq} has no output to record")
        rest = [effect_json(e) for e in effects if not isinstance(e, Drive | Publish)]
        if not rest:  # most ticks: the bytes of the model below, without building it
            return _TICK_OUT_JSON.dump_json({"seq": seq, "output": output, "effects": rest})
        record = TickOut.model_construct(seq=seq, output=output, effects=rest)
    else:
        record = EffectsOut.model_construct(seq=seq, effects=[effect_json(e) for e in effects])
    return record.model_dump_json().encode()


def effect_json(effect: Effect) -> dict[str, Any]:
    """One effect as a JSON object with a "type"."""
    match effect:
        case Persist(record, wire):
            kind = "event" if isinstance(record, Event) else "cmd"
            if isinstance(record, Zone):
                kind = "zone"
            return {
                "type": "persist",
                "kind": kind,
                "record": record.model_dump(mode="json"),
                "wire": base64.b64encode(wire).decode(),
            }
        case Publish(key, message):
            return {"type": "publish", "key": key, "message": message.model_dump(mode="json")}
        case Relay(key, payload):
            return {"type": "relay", "key": key, "payload": base64.b64encode(payload).decode()}
        case Reply(key, payload):
            return {"type": "reply", "key": key, "payload": base64.b64encode(payload).decode()}
        case Drive(command):
            return {"type": "drive", "command": dataclasses.asdict(command)}
        case Control(action, operator):
            return {"type": "control", "action": action, "operator": operator}
        case Fetch(reason):
            return {"type": "fetch", "reason": reason}
        case Rejected(reason, detail):
            return {"type": "rejected", "reason": reason, "detail": detail}
        case Log(level, message):
            return {"type": "log", "level": level, "message": message}
        case _:
            assert_never(effect)


def tick_facts(item: CoreInput, output: TickOutput | None) -> TickFacts | None:
    """The facts beside a tick's result; None for any other input."""
    if output is None or not isinstance(item, Tick):
        return None
    state = output.state
    return TickFacts(output.phi_changed, item.wall_time, state.lat, state.lon, state.heading)


def admitted_messages(data: bytes) -> list[Event | OperatorCommand]:
    """The events and commands an `/swarmd/out/effects` record says were persisted: what
    the core admitted, not merely what it was sent."""
    record = EffectsOut.model_validate_json(data)
    out: list[Event | OperatorCommand] = []
    for effect in record.effects:
        if effect.get("type") != "persist":
            continue
        model = Event if effect.get("kind") == "event" else OperatorCommand
        out.append(model.model_validate(effect["record"], strict=False))
    return out
