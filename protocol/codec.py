"""msgpack wire format: bytes in, validated models out, and back. No I/O.

Every message is the map ``{"v": SCHEMA_VERSION, "t": <tag>, "b": <body>}``. The
body is the model's fields by name, except for two packed fields that keep big
messages small and cheap to validate:

* ``CkUpdate``: ``"c"`` (instead of ``coefficients``) is k*k little-endian float32
  values as one bin, 400 bytes for K=10.
* ``Region`` (inside ``OperatorCommand.regions``): ``points`` / ``polygon`` are
  little-endian float64 ``x, y`` pairs as one bin; an unset shape is omitted.
* ``Zone``: ``polygon`` is little-endian float64 ``x, y`` pairs as one bin, as for a region.

Packing the only long sequences as bin also lets the unpacker's array limit stay
small: msgpack pre-allocates an array from its header, so a hostile message of
nested headers would otherwise claim ``depth * max_array_len`` slots from a few
bytes.

Anything a peer sends that is not a valid message raises ``DecodeError``, never
another exception, so a daemon needs one ``except`` around ``decode`` and can count
rejections with ``reason_code``.
"""

from __future__ import annotations

import functools
import math
import struct
from collections.abc import Iterator
from typing import Any, Final, TypeVar, cast, overload

import msgpack
from pydantic import ValidationError

from .keys import MAX_MESSAGE_BYTES, MAX_PEERS, MAX_REGIONS, SCHEMA_VERSION
from .models import (
    FROM_FLOAT32,
    AgentState,
    CkUpdate,
    ControlRequest,
    Event,
    Message,
    OperatorCommand,
    Point,
    Zone,
)

__all__ = ["TAGS", "DecodeError", "EncodeError", "decode", "encode", "reason_code"]

M = TypeVar("M", CkUpdate, AgentState, Event, OperatorCommand, ControlRequest, Zone)

TAGS: Final[dict[type[Message], str]] = {
    CkUpdate: "ck",
    AgentState: "state",
    Event: "event",
    OperatorCommand: "cmd",
    ControlRequest: "ctl",
    Zone: "zone",
}
_BY_TAG: Final[dict[str, type[Message]]] = {tag: cls for cls, tag in TAGS.items()}
_ENVELOPE_KEYS: Final = frozenset(("v", "t", "b"))
_is_str: Final = str.__instancecheck__
"""``isinstance(x, str)`` as one C call per key (a body has about 20)."""

_UNPACK_LIMITS: Final[dict[str, int]] = {
    # Strings and bins need their bytes present, so the message size bounds them;
    # keeping them generous lets pydantic name the offending field instead.
    "max_str_len": MAX_MESSAGE_BYTES,
    "max_bin_len": MAX_MESSAGE_BYTES,
    # Arrays and maps are pre-allocated from their headers: keep them to what a
    # valid message can contain.
    "max_array_len": max(MAX_PEERS, MAX_REGIONS, 2),
    "max_map_len": 32,
    "max_ext_len": 0,
}


class DecodeError(ValueError):
    """A received message was rejected; ``field`` is the dotted path of the culprit
    ("message" for the bytes as a whole), ``code`` a stable key for counters."""

    def __init__(self, field: str, reason: str, code: str | None = None) -> None:
        super().__init__(field, reason, code)
        self.field = field
        self.reason = reason
        self.code = code if code is not None else _field_code(field)

    def __str__(self) -> str:
        return f"{self.field}: {self.reason}"


class EncodeError(ValueError):
    """A model cannot be put on the wire (it would exceed MAX_MESSAGE_BYTES)."""


def reason_code(err: DecodeError) -> str:
    """Short, stable key to count rejections by: "size", "msgpack", "envelope",
    "version", "type", "bounds" or "field:<path without indices>" (an unknown key
    counts as "field:<parent>.*", e.g. "field:*" or "field:vehicle.*")."""
    return err.code


def _field_code(field: str) -> str:
    # Indices would turn one kind of fault into unboundedly many counter keys.
    parts = [p for p in field.split(".") if not p.isdigit()]
    return "field:" + ".".join(parts)


# -- encoding -----------------------------------------------------------------------


def encode(msg: Message) -> bytes:
    """The wire bytes of ``msg``; raises EncodeError if they exceed the size limit."""
    tag = TAGS.get(type(msg))
    if tag is None:
        raise TypeError(f"cannot encode {type(msg).__name__}; expected one of the messages")
    body = msg.model_dump()
    if isinstance(msg, CkUpdate):
        coefficients = body.pop("coefficients")
        body["c"] = struct.pack(f"<{len(coefficients)}f", *coefficients)
    elif isinstance(msg, OperatorCommand):
        body["regions"] = [_region_to_wire(r) for r in body["regions"]]
    elif isinstance(msg, Zone):
        body["polygon"] = _pairs_to_wire(body["polygon"])
    data: bytes = msgpack.packb({"v": SCHEMA_VERSION, "t": tag, "b": body}, use_bin_type=True)
    if len(data) > MAX_MESSAGE_BYTES:
        raise EncodeError(
            f"{type(msg).__name__} encodes to {len(data)} bytes, over the "
            f"{MAX_MESSAGE_BYTES}-byte limit"
        )
    return data


def _pairs_to_wire(pts: Any) -> bytes:
    return struct.pack(f"<{2 * len(pts)}d", *(c for p in pts for c in p))


def _region_to_wire(region: dict[str, Any]) -> dict[str, bytes]:
    out: dict[str, bytes] = {}
    for name in ("points", "polygon"):
        pts = region[name]
        if pts is not None:
            out[name] = _pairs_to_wire(pts)
    return out


# -- decoding -----------------------------------------------------------------------


@overload
def decode(
    data: bytes | bytearray | memoryview,
    expected: None = None,
    *,
    bounds: tuple[float, float] | None = None,
    margin: float = 0.05,
) -> Message: ...


@overload
def decode(
    data: bytes | bytearray | memoryview,
    expected: type[M],
    *,
    bounds: tuple[float, float] | None = None,
    margin: float = 0.05,
) -> M: ...


def decode(
    data: bytes | bytearray | memoryview,
    expected: type[Any] | None = None,
    *,
    bounds: tuple[float, float] | None = None,
    margin: float = 0.05,
) -> Message:
    """Validate received bytes into a message, or raise DecodeError.

    ``expected`` rejects any other message type (field "t"). With ``bounds=(L1, L2)``
    every position must lie in ``[-margin, L + margin]`` per axis (workspace units).
    Misuse of the arguments themselves raises TypeError / ValueError.
    """
    if expected is not None and expected not in TAGS:
        raise TypeError(f"expected must be a message type, got {expected!r}")
    if bounds is not None and not _known_bounds(bounds, margin):
        _check_bounds_arg(bounds, margin)
        _remember_bounds(bounds, margin)
    if type(data) is not bytes and not isinstance(data, bytes | bytearray | memoryview):
        raise TypeError(f"data must be bytes, got {type(data).__name__}")

    size = len(data) if type(data) is bytes else memoryview(data).nbytes
    if size > MAX_MESSAGE_BYTES:
        raise DecodeError(
            "message", f"{size} bytes over limit of {MAX_MESSAGE_BYTES} bytes", "size"
        )
    cls, body = _unpack_envelope(_unpack(data))
    if expected is not None and cls is not expected:
        raise DecodeError("t", f"expected {TAGS[expected]!r}, got {TAGS[cls]!r}", "type")
    msg: Message
    try:
        if cls is CkUpdate:
            fields = _ck_fields(body)
            # Coefficients from float32 bytes need no second rounding (`FROM_FLOAT32`).
            context = FROM_FLOAT32 if "c" in body else None
            msg = cls.__pydantic_validator__.validate_python(fields, context=context)
        else:
            # What `model_validate` calls, without its Python wrapper (per message).
            msg = cls.__pydantic_validator__.validate_python(_body_to_fields(cls, body))
    except ValidationError as exc:
        raise _from_validation_error(exc) from None
    if bounds is not None:
        _check_positions(msg, bounds, margin)
    return msg


_CHECKED_BOUNDS: set[tuple[tuple[float, float], float]] = set()
"""(bounds, margin) pairs `_check_bounds_arg` accepted: a daemon decodes every message
against the same workspace, so it is checked once (two floats and a float only)."""


def _plain_bounds(bounds: object, margin: object) -> bool:
    return (
        type(bounds) is tuple
        and len(bounds) == 2
        and type(bounds[0]) is float
        and type(bounds[1]) is float
        and type(margin) is float
    )


def _known_bounds(bounds: tuple[float, float], margin: float) -> bool:
    return _plain_bounds(bounds, margin) and (bounds, margin) in _CHECKED_BOUNDS


def _remember_bounds(bounds: tuple[float, float], margin: float) -> None:
    if _plain_bounds(bounds, margin) and len(_CHECKED_BOUNDS) < 64:
        _CHECKED_BOUNDS.add((bounds, margin))


def _check_bounds_arg(bounds: tuple[float, float], margin: float) -> None:
    if len(bounds) != 2 or not all(math.isfinite(x) and x > 0 for x in bounds):
        raise ValueError(f"bounds must be two finite positive lengths, got {bounds!r}")
    if not (math.isfinite(margin) and margin >= 0):
        raise ValueError(f"margin must be finite and >= 0, got {margin!r}")


def _reject_ext(code: int, data: bytes) -> Any:
    raise ValueError(f"ext type {code} is not allowed")


_unpackb: Final = functools.partial(
    msgpack.unpackb,
    raw=False,
    strict_map_key=True,
    # Tuples are what the strict models accept for sequences.
    use_list=False,
    ext_hook=_reject_ext,
    **_UNPACK_LIMITS,
)
"""`msgpack.unpackb` with the wire's options, bound once (not a dict of keywords per call)."""


def _unpack(data: bytes | bytearray | memoryview) -> object:
    try:
        return _unpackb(data)
    except Exception as exc:
        # The unpacker signals hostile input through several unrelated exception
        # types (ValueError, StackError, FormatError, ExtraData, OutOfData...); for a
        # peer they all mean the same thing.
        reason = str(exc) or type(exc).__name__
        raise DecodeError("message", f"invalid msgpack: {reason}", "msgpack") from None


def _unpack_envelope(obj: object) -> tuple[type[Message], dict[str, Any]]:
    if not isinstance(obj, dict):
        raise DecodeError("message", f"expected a map envelope, got {_kind(obj)}", "envelope")
    for key in ("v", "t", "b"):
        if key not in obj:
            raise DecodeError(key, "missing from envelope", "envelope")
    if len(obj) != 3:  # the three are there: anything more is a key too many
        extra = [k for k in obj if k not in _ENVELOPE_KEYS]
        raise DecodeError("message", f"unexpected envelope key {_short(extra[0])}", "envelope")

    version = obj["v"]
    if type(version) is not int:
        raise DecodeError("v", f"expected an integer version, got {_kind(version)}", "version")
    if version != SCHEMA_VERSION:
        raise DecodeError(
            "v",
            f"unsupported schema version {version} (this build speaks {SCHEMA_VERSION})",
            "version",
        )

    tag = obj["t"]
    if not isinstance(tag, str):
        raise DecodeError("t", f"expected a type tag string, got {_kind(tag)}", "type")
    cls = _BY_TAG.get(tag)
    if cls is None:
        raise DecodeError("t", f"unknown message type {_short(tag)}", "type")

    body = obj["b"]
    if not isinstance(body, dict):
        raise DecodeError("b", f"expected a map body, got {_kind(body)}", "envelope")
    if not all(map(_is_str, body)):
        raise DecodeError("b", "body keys must be strings", "envelope")
    return cls, body


def _body_to_fields(cls: type[Message], body: dict[str, Any]) -> dict[str, Any]:
    if cls is CkUpdate:
        return _ck_fields(body)
    if cls is OperatorCommand:
        return _command_fields(body)
    if cls is Zone:
        return _zone_fields(body)
    return body


def _ck_fields(body: dict[str, Any]) -> dict[str, Any]:
    if "coefficients" in body:
        raise DecodeError("coefficients", "not a wire field; coefficients travel in 'c'")
    fields = dict(body)
    if "c" not in fields:
        return fields  # pydantic reports the missing field under its model name
    raw = fields.pop("c")
    if not isinstance(raw, bytes):
        raise DecodeError("coefficients", f"expected float32 bytes, got {_kind(raw)}")
    if len(raw) % 4:
        raise DecodeError("coefficients", f"expected whole float32 values, got {len(raw)} bytes")
    fields["coefficients"] = struct.unpack(f"<{len(raw) // 4}f", raw)
    return fields


def _command_fields(body: dict[str, Any]) -> dict[str, Any]:
    regions = body.get("regions")
    if not isinstance(regions, tuple):
        return body  # let pydantic describe what is wrong
    fields = dict(body)
    fields["regions"] = tuple(_region_fields(i, r) for i, r in enumerate(regions))
    return fields


def _region_fields(index: int, region: object) -> object:
    if not isinstance(region, dict):
        return region
    fields = dict(region)
    for name in ("points", "polygon"):
        raw = fields.get(name)
        if raw is None:
            continue
        fields[name] = _pairs_from_wire(f"regions.{index}.{name}", raw)
    return fields


def _zone_fields(body: dict[str, Any]) -> dict[str, Any]:
    if "polygon" not in body:
        return body  # pydantic reports the missing field
    fields = dict(body)
    fields["polygon"] = _pairs_from_wire("polygon", body["polygon"])
    return fields


def _pairs_from_wire(where: str, raw: object) -> tuple[tuple[float, float], ...]:
    if not isinstance(raw, bytes):
        raise DecodeError(where, f"expected float64 (x, y) bytes, got {_kind(raw)}")
    if len(raw) % 16:
        raise DecodeError(where, f"expected whole (x, y) float64 pairs, got {len(raw)} bytes")
    flat = struct.unpack(f"<{len(raw) // 8}d", raw)
    return tuple(zip(flat[0::2], flat[1::2], strict=True))


_UNKNOWN_KEY_ERRORS: Final = frozenset(("extra_forbidden", "invalid_key"))


def _from_validation_error(exc: ValidationError) -> DecodeError:
    first = exc.errors(include_url=False, include_input=False)[0]
    loc = first["loc"]
    index = first.get("ctx", {}).get("index") if first["type"] == "invalid_id" else None
    if type(index) is int:
        loc = (*loc, index)  # an id in a list checked at once (`AgentState.peers`)
    field = ".".join(_loc_part(part) for part in loc) or "b"
    code = None
    if first["type"] in _UNKNOWN_KEY_ERRORS:
        # The key is the sender's choice; counting by it would let a peer mint
        # unboundedly many counter keys.
        code = _field_code(".".join(_loc_part(p) for p in (*loc[:-1], "*")))
    return DecodeError(field, first["msg"], code)


def _loc_part(part: object) -> str:
    text = str(part)
    return text if len(text) <= 64 else text[:61] + "..."


def check_positions(msg: Message, bounds: tuple[float, float], margin: float = 0.05) -> None:
    """Raise DecodeError ("bounds") if a position of `msg` lies outside the workspace
    ``[-margin, L + margin]`` per axis (workspace units), as `decode(bounds=...)` does."""
    _check_bounds_arg(bounds, margin)
    _check_positions(msg, bounds, margin)


def _check_positions(msg: Message, bounds: tuple[float, float], margin: float) -> None:
    if type(msg) is CkUpdate:
        return  # no position (its plan is quantized within the workspace by construction)
    if type(msg) is AgentState or type(msg) is Event:
        # The common case, one position inside: two comparisons, no generator. (Anything
        # else, or a position outside, goes the long way, which names the culprit.)
        x, y = msg.position
        if -margin <= x <= bounds[0] + margin and -margin <= y <= bounds[1] + margin:
            return
    for field, point in _positions(msg):
        for axis, (value, length) in enumerate(zip(point, bounds, strict=True)):
            if not -margin <= value <= length + margin:
                name = "xy"[axis]
                raise DecodeError(
                    field,
                    f"{name}={value!r} outside workspace [{-margin:.6g}, {length + margin:.6g}]",
                    "bounds",
                )


def _positions(msg: Message) -> Iterator[tuple[str, Point]]:
    if isinstance(msg, AgentState | Event):
        yield "position", msg.position
    elif isinstance(msg, OperatorCommand):
        for i, region in enumerate(msg.regions):
            for name in ("points", "polygon"):
                pts = cast("tuple[Point, ...] | None", getattr(region, name))
                for j, p in enumerate(pts or ()):
                    yield f"regions.{i}.{name}.{j}", p
    elif isinstance(msg, Zone):
        for j, p in enumerate(msg.polygon):
            yield f"polygon.{j}", p


_MSGPACK_KINDS: Final[dict[type, str]] = {
    dict: "map",
    tuple: "array",
    str: "str",
    bytes: "bin",
    int: "int",
    float: "float",
    bool: "bool",
    type(None): "nil",
}


def _short(value: object, limit: int = 40) -> str:
    # Peer-chosen strings end up in logs; keep them from flooding one.
    text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _kind(obj: object) -> str:
    # Peers are not necessarily Python; name what they sent in msgpack terms.
    return _MSGPACK_KINDS.get(type(obj), type(obj).__name__)
