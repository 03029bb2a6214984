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

import functools
import itertools
import struct
import threading
from collections.abc import Callable
from typing import Any

MESSAGE_OPCODE = 0x05
"""MCAP's Message record opcode."""
MESSAGE_INDEX_OPCODE = 0x07
"""MCAP's Message Index record opcode."""
_HEADER = struct.Struct("<BQHIQQ")
"""opcode, record length, channel id, sequence, log time, publish time."""
_FIXED = 22
"""A Message record's bytes before its data: channel 2, sequence 4, log and publish time 8 + 8."""


@functools.cache
def packed_index_type(base: type[Any]) -> type[Any]:
    """`mcap.records.MessageIndex` whose `write` packs its entries in one `struct.pack`
    (the library writes two 8-byte values per message, one call each, when a chunk ends):
    the same bytes."""

    class PackedMessageIndex(base):
        def write(self, stream: Any) -> None:
            records = self.records
            stream.start_record(MESSAGE_INDEX_OPCODE)
            stream.write(
                struct.pack(
                    f"<HI{2 * len(records)}Q",
                    self.channel_id,
                    16 * len(records),
                    *itertools.chain.from_iterable(records),
                )
            )
            stream.finish_record()

    return PackedMessageIndex


ZSTD_LEVEL = 1
"""The zstd level chunks are compressed at (`mcap` itself uses the library's default, 3):
on the recorder's chunks level 1 takes about half the CPU for a ratio within 2 % (188 vs
104 us a 48 KB chunk, ratio 2.46 vs 2.43; notes/h-rx/round6.md). Any level reads back."""


class ReusedZstd:
    """Stands in for the `zstandard` module in `mcap.writer`, which compresses each chunk
    with `zstandard.compress(data)`: a new compressor (and its context's memory) per chunk,
    at level 3. This one keeps a compressor per thread (a compressor is not shared between
    threads) at `level` (a call that names its level gets that level): the bytes of
    ``ZstdCompressor(level=level).compress(data)``, which is what `zstandard.compress`
    calls."""

    def __init__(self, module: Any, level: int = ZSTD_LEVEL) -> None:
        self.module = module
        self.level = level
        self._local = threading.local()

    def compress(self, data: bytes, level: int | None = None) -> bytes:
        level = self.level if level is None else level
        compressors = getattr(self._local, "compressors", None)
        if compressors is None:
            compressors = self._local.compressors = {}
        compressor = compressors.get(level)
        if compressor is None:
            compressor = compressors[level] = self.module.ZstdCompressor(level=level)
        data = compressor.compress(data)
        return data

    def __getattr__(self, name: str) -> Any:
        return getattr(self.module, name)


class DeferredLz4:
    """Stands in for the `lz4` package in `mcap.writer`, which imports ``lz4.frame`` at its
    own import and uses it only to compress an LZ4 chunk: the real ``lz4.frame`` (six
    modules and two extension libraries, 0.25 MB of RSS; notes/h-mem-round7.md) loads on the
    first such chunk."""

    @property
    def frame(self) -> Any:
        import lz4.frame  # type: ignore[import-untyped]

        return lz4.frame


def import_mcap_writer() -> Any:
    """`mcap.writer`, imported (the first time) without ``lz4.frame`` (`DeferredLz4`), unless
    lz4 is imported already or not installed (then mcap says LZ4 is unsupported, as it
    would)."""
    import sys

    if "mcap.writer" not in sys.modules and "lz4" not in sys.modules:
        import importlib.util

        installed = importlib.util.find_spec("lz4") is not None
        sys.modules["lz4"] = None  # type: ignore[assignment]  # mcap.writer: lz4 = None
        try:
            import mcap.writer
        finally:
            del sys.modules["lz4"]
        if installed and mcap.writer.lz4 is None:
            mcap.writer.lz4 = DeferredLz4()
    import mcap.writer

    return mcap.writer


def reuse_zstd_compressor() -> None:
    """Let `mcap.writer` compress its chunks through `ReusedZstd` (once per process: every
    MCAP file this process writes is then compressed at `ZSTD_LEVEL`)."""
    try:
        import mcap.writer as mcap_writer
    except ImportError:  # pragma: no cover - mcap is a dependency of the recorder
        return
    module = getattr(mcap_writer, "zstandard", None)
    if module is None or isinstance(module, ReusedZstd):
        return
    if callable(getattr(module, "compress", None)) and hasattr(module, "ZstdCompressor"):
        mcap_writer.zstandard = ReusedZstd(module)  # type: ignore[assignment]


class ChunkAppender:
    """`add(channel_id, log_time, data, publish_time, sequence)` as `writer.add_message`."""

    def __init__(self, writer: Any) -> None:
        self.writer = writer
        self.fast = False
        reuse_zstd_compressor()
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
            self._index_type = packed_index_type(MessageIndex)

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
