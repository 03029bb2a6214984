"""Adding a message to an MCAP file's open chunk in one step, with the bytes `mcap` writes.

`mcap.writer.Writer.add_message` is pure Python: a `Message` record built, then the
statistics, the chunk builder, the message index and eight small writes into a `BytesIO`
(a placeholder length, patched after a seek). The recorder adds a few messages every tick,
on the control loop's thread (issue #17, notes/h-cpu-round4.md). `ChunkAppender.add` does
exactly the same bookkeeping and writes the record with one `struct.pack`: the file is the
same byte for byte (`tests/swarmd/test_recorder_messages.py` writes one file both ways).

It reaches into the writer's private state (names mangled by `Writer`), so it only takes
over when that state looks as expected (`ChunkAppender.attach`); otherwise, or with
chunking off, `add` hands every message to `Writer.add_message`.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from typing import Any

MESSAGE_OPCODE = 0x05
"""MCAP's Message record opcode."""
_HEADER = struct.Struct("<BQHIQQ")
"""opcode, record length, channel id, sequence, log time, publish time."""
_FIXED = 22
"""A Message record's bytes before its data: channel 2, sequence 4, log and publish time 8 + 8."""


class ChunkAppender:
    """`add(channel_id, log_time, data, publish_time, sequence)` as `writer.add_message`."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer
        self.fast = False
        self._statistics: Any = None
        self._chunk: Any = None
        self._buffer: Any = None
        self._maybe_finalize: Callable[[], None] | None = None
        self._index_type: Any = None
        self.attach()

    def attach(self) -> None:
        """Take over if the writer's private state is what `mcap` 1.x keeps."""
        writer = self.writer
        statistics = getattr(writer, "_Writer__statistics", None)
        chunk = getattr(writer, "_Writer__chunk_builder", None)
        maybe_finalize = getattr(writer, "_Writer__maybe_finalize_chunk", None)
        record_writer = getattr(chunk, "record_writer", None)
        buffer = getattr(record_writer, "_buffer", None)
        try:
            from mcap.records import MessageIndex
        except ImportError:  # pragma: no cover - mcap is a dependency of the recorder
            return
        self.fast = (
            chunk is not None
            and callable(maybe_finalize)
            and isinstance(getattr(statistics, "message_count", None), int)
            and isinstance(getattr(statistics, "channel_message_counts", None), dict)
            and isinstance(getattr(chunk, "message_indices", None), dict)
            and isinstance(getattr(chunk, "num_messages", None), int)
            and callable(getattr(buffer, "write", None))
            and callable(getattr(buffer, "tell", None))
        )
        if self.fast:
            self._statistics = statistics
            self._chunk = chunk
            self._maybe_finalize = maybe_finalize
            self._index_type = MessageIndex

    def add(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int
    ) -> None:
        if not self.fast:
            self.writer.add_message(
                channel_id,
                log_time=log_time,
                data=data,
                publish_time=publish_time,
                sequence=sequence,
            )
            return
        statistics = self._statistics
        if statistics.message_count == 0:
            statistics.message_start_time = log_time
        else:
            statistics.message_start_time = min(log_time, statistics.message_start_time)
        statistics.message_end_time = max(log_time, statistics.message_end_time)
        counts = statistics.channel_message_counts
        counts[channel_id] = counts.get(channel_id, 0) + 1
        statistics.message_count += 1
        chunk = self._chunk
        if chunk.num_messages == 0:
            chunk.message_start_time = log_time
        else:
            chunk.message_start_time = min(chunk.message_start_time, log_time)
        chunk.message_end_time = max(chunk.message_end_time, log_time)
        # The chunk's record writer swaps its buffer for a new one whenever a chunk ends.
        buffer = chunk.record_writer._buffer
        index = chunk.message_indices.get(channel_id)
        if not index:
            index = chunk.message_indices[channel_id] = self._index_type(
                channel_id=channel_id, records=[]
            )
        index.records.append((log_time, buffer.tell()))
        chunk.num_messages += 1
        buffer.write(
            _HEADER.pack(
                MESSAGE_OPCODE, _FIXED + len(data), channel_id, sequence, log_time, publish_time
            )
        )
        buffer.write(data)
        maybe_finalize = self._maybe_finalize
        assert maybe_finalize is not None
        maybe_finalize()
