"""The recorder's own records (phi changes, rejections, timings) and their common base."""

from __future__ import annotations

import dataclasses

from pydantic import BaseModel, ConfigDict, TypeAdapter, with_config

from swarmd.core import AgentCore


class Record(BaseModel):
    """One recorded message. Lax validation on decode (JSON arrays become the dataclasses'
    tuples); the protocol models nested inside stay strict. "constants" keeps a NaN a NaN
    instead of a null."""

    model_config = ConfigDict(frozen=True, ser_json_inf_nan="constants")


class PhiChange(Record):
    seq: int
    revision: int
    k: int
    phik: tuple[float, ...]
    """k*k values, row-major."""
    events: tuple[str, ...]
    """Ids of the active events phi was composed from."""
    commands: tuple[str, ...]
    """Ids of the active operator commands."""


class Rejection(Record):
    seq: int
    """The last input recorded before the rejection."""
    reason: str
    detail: str
    suppressed: int = 0
    """Rejections for the same reason not written since the previous record (rate limit)."""


class Timing(Record):
    seq: int
    feed_us: float
    """How long the core took over this tick."""
    record_us: float
    """Time spent recording since the previous tick's timing record (flushes included)."""


@with_config(ConfigDict(ser_json_inf_nan="constants"))
@dataclasses.dataclass
class _TimingFields:
    seq: int
    feed_us: float
    record_us: float


_TIMING_JSON = TypeAdapter(_TimingFields)


def timing_json(seq: int, feed_us: float, record_us: float) -> bytes:
    """`Timing(seq=..., ...).model_dump_json().encode()`, without validating and dumping the
    model once per tick: the same serializers of the same fields (a dataclass's own floats
    keep the config: a NaN is a NaN), so the same bytes (tests/swarmd/test_recorder_json.py).
    """
    return _TIMING_JSON.dump_json(_TimingFields(seq, feed_us, record_us))


def phi_record(seq: int, core: AgentCore) -> PhiChange:
    return PhiChange(
        seq=seq,
        revision=core.phi_revision,
        k=core.settings.k,
        phik=tuple(core.phik.ravel().tolist()),
        events=tuple(e.id for e in core.events.active()),
        commands=tuple(c.id for c in core.commands.active()),
    )
