"""The daemon's flight recorder: every core input and result, to MCAP, for replay and Foxglove.

File format (``swarmd-mcap/3``, `format`; the reader also reads ``swarmd-mcap/2``), one
MCAP file per segment, JSON messages with JSON Schemas except where said:

* Right after the MCAP header, a metadata record ``swarmd.header`` (the full DaemonConfig,
  the code version, the CoreSettings, the events and commands the core held when the segment
  began, the first input sequence number) and an attachment ``core.json``, a snapshot of the
  core at that point as JSON data (`snapshot`). Segment 0 can be rebuilt from the header
  alone; later segments start from the snapshot, so every file replays on its own, and
  `tools.logs.replay` also chains a run's segments through one core.
* ``/swarmd/in/*``: every input in the order it was fed (`inputs`), each with a sequence
  number (``seq``, also the MCAP sequence) that increases by one across all input channels
  and segments. The MCAP log time is the wall clock when the input reached the core. Bytes
  from the bus (``/swarmd/in/received``) are msgpack records that carry them unchanged,
  without a schema. Since format 3 the records a tick heard are written together as one
  ``/swarmd/in/received_batch`` message (the writer's cost per MCAP message is then paid
  once per tick, not once per peer message); `reader` splits batches, so both layouts read
  as the same entries. Under a flood, inputs the core only rejected are kept a few per reason
  and second (they changed nothing; the gap they leave in ``seq`` is counted by replay).
* ``/swarmd/out/tick`` (what a tick decided, and its other effects), ``/swarmd/out/effects``
  (the effects of any other input, when there are any), ``/swarmd/phi`` (phi_k when it
  changed), ``/swarmd/rejection``, ``/swarmd/timing`` and ``/swarmd/location``
  (``foxglove.LocationFix`` when the vehicle reports WGS84).

Floats are written in their shortest round-tripping form (NaN/Infinity as the JSON
constants Python reads), so decoding gives back bit-identical inputs. The `writer` finishes
a segment every 30 s or `max_bytes` and prunes old ones; at each start it makes any file a
crash left unfinished complete again (`repair`), so every file opens with the standard MCAP
tools. The `reader` reads files back, also when cut short; `live` streams the JSON channels
to Foxglove. Rejections (not core inputs) are rate limited per reason, so a flood of bad
messages does not become a flood of writes.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

from swarmd.core import AgentCore
from swarmd.recorder.base import NullRecorder, Recorder, TeeRecorder
from swarmd.recorder.encoder import REJECTIONS_PER_SECOND, RecordEncoder
from swarmd.recorder.format import (
    CHUNK_SIZE,
    FORMAT,
    HEADER,
    RECORD_TYPES,
    SUFFIX,
    code_version,
    schemas,
    settings_from_dict,
    settings_to_dict,
    source_hash,
)
from swarmd.recorder.inputs import (
    BATCHED_TOPICS,
    BOOK_RESULT_TOPICS,
    TOPIC_RECEIVED_BATCH,
    EffectsOut,
    TickIn,
    TickOut,
    admitted_messages,
    decode_batch,
    decode_input,
    effect_json,
    encode_batch,
    encode_input,
    encode_result,
    input_topic,
    is_tick,
    rejected_only,
    result_topic,
)
from swarmd.recorder.live import LiveRecorder
from swarmd.recorder.location import LOCATION_FIX_SCHEMA, TOPIC_LOCATION, location_fix
from swarmd.recorder.reader import Entry, LogError, LogFile, find_logs, group_runs
from swarmd.recorder.records import PhiChange, Record, Rejection, Timing, phi_record
from swarmd.recorder.repair import rewrite
from swarmd.recorder.snapshot import SNAPSHOT, SnapshotError, restore, snapshot
from swarmd.recorder.writer import FLUSH_INTERVAL_S, McapRecorder, segment_name

if TYPE_CHECKING:
    from swarmd.config import DaemonConfig

log = logging.getLogger("swarmd.recorder")

__all__ = [
    "BATCHED_TOPICS",
    "BOOK_RESULT_TOPICS",
    "CHUNK_SIZE",
    "FLUSH_INTERVAL_S",
    "FORMAT",
    "HEADER",
    "LOCATION_FIX_SCHEMA",
    "RECORD_TYPES",
    "REJECTIONS_PER_SECOND",
    "SNAPSHOT",
    "SUFFIX",
    "TOPIC_LOCATION",
    "TOPIC_RECEIVED_BATCH",
    "EffectsOut",
    "Entry",
    "LiveRecorder",
    "LogError",
    "LogFile",
    "McapRecorder",
    "NullRecorder",
    "PhiChange",
    "Record",
    "RecordEncoder",
    "Recorder",
    "Rejection",
    "SnapshotError",
    "TeeRecorder",
    "TickIn",
    "TickOut",
    "Timing",
    "admitted_messages",
    "code_version",
    "decode_batch",
    "decode_input",
    "effect_json",
    "encode_batch",
    "encode_input",
    "encode_result",
    "find_logs",
    "group_runs",
    "input_topic",
    "is_tick",
    "location_fix",
    "phi_record",
    "recorder_for_daemon",
    "rejected_only",
    "restore",
    "result_topic",
    "rewrite",
    "schemas",
    "segment_name",
    "settings_from_dict",
    "settings_to_dict",
    "snapshot",
    "source_hash",
]


def recorder_for_daemon(config: DaemonConfig, core: AgentCore) -> Recorder:
    """The daemon's recorder: the MCAP log when `[record] enabled`, plus the live Foxglove
    stream when the config names a `foxglove_port` (the live view needs foxglove-sdk)."""
    recorders: list[Recorder] = []
    if config.record.enabled:
        recorders.append(McapRecorder.for_daemon(config, core))
    # Read leniently: the live view is optional and its config field may be absent.
    port = getattr(config.record, "foxglove_port", None)
    if port:
        try:
            recorders.append(LiveRecorder(core, port=int(port)))
        except Exception as err:
            log.warning("recorder: no live Foxglove view (%s: %s)", type(err).__name__, err)
    if not recorders:
        return NullRecorder()
    return recorders[0] if len(recorders) == 1 else TeeRecorder(*recorders)
