"""The recorder's one-step MCAP message path writes the very bytes `mcap` itself writes."""

from __future__ import annotations

import io
import random
from types import SimpleNamespace

import mcap.writer
import pytest
import zstandard
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from swarmd.recorder.messages import ZSTD_LEVEL, ChunkAppender, ReusedZstd


def _write(fast: bool, compression: CompressionType, chunk_size: int) -> bytes:
    stream = io.BytesIO()
    writer = Writer(stream, chunk_size=chunk_size, compression=compression)
    writer.start(profile="", library="test")
    schema = writer.register_schema(name="s", encoding="jsonschema", data=b"{}")
    channels = [
        writer.register_channel(topic=f"/t{i}", message_encoding="json", schema_id=schema)
        for i in range(3)
    ]
    if fast:
        append = ChunkAppender(writer)
        assert append.fast  # the private state it needs is there (else this test means nothing)
    rng = random.Random(5)
    time = 1_000_000_000
    for n in range(700):
        # Log times that go back now and then (the batch's first record), sequences that
        # wrap, empty and large messages, chunks that fill up and flushes between them.
        time += rng.randint(-50, 10_000)
        data = bytes(rng.getrandbits(8) for _ in range(rng.choice((0, 3, 40, 900))))
        channel = rng.choice(channels)
        sequence = (n * 7919) & 0xFFFFFFFF
        publish = time + rng.randint(0, 99)
        if fast:
            append.add(channel, time, data, publish, sequence)
        else:
            writer.add_message(
                channel, log_time=time, data=data, publish_time=publish, sequence=sequence
            )
        if n % 97 == 0:
            writer.flush()
    writer.finish()
    return stream.getvalue()


@pytest.mark.parametrize("compression", [CompressionType.NONE, CompressionType.ZSTD])
@pytest.mark.parametrize("chunk_size", [2048, 64 * 1024])
def test_the_file_is_the_same_byte_for_byte(
    compression: CompressionType, chunk_size: int, monkeypatch: pytest.MonkeyPatch
) -> None:
    fast = _write(True, compression, chunk_size)
    # The reference is the library alone: its own message index writes and a new
    # compressor per chunk (at the recorder's level: `zstandard.compress` is at level 3).
    assert isinstance(mcap.writer.zstandard, ReusedZstd)
    fresh = SimpleNamespace(
        compress=lambda data: zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(data)
    )
    monkeypatch.setattr(mcap.writer, "zstandard", fresh)
    assert fast == _write(False, compression, chunk_size)
    assert mcap.writer.zstandard is fresh
    reader = make_reader(io.BytesIO(fast))
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    assert summary.statistics.message_count == 700
    assert sum(1 for _ in reader.iter_messages()) == 700


def test_a_writer_without_the_expected_state_gets_every_message_itself() -> None:
    class Plain:
        def __init__(self) -> None:
            self.added: list[tuple[int, int, bytes, int, int]] = []

        def add_message(
            self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int
        ) -> None:
            self.added.append((channel_id, log_time, data, publish_time, sequence))

    plain = Plain()
    append = ChunkAppender(plain)
    assert not append.fast
    append.add(1, 10, b"x", 11, 12)
    assert plain.added == [(1, 10, b"x", 11, 12)]


def test_unchunked_writers_take_the_plain_path() -> None:
    stream = io.BytesIO()
    writer = Writer(stream, use_chunking=False)
    writer.start()
    channel = writer.register_channel(topic="/t", message_encoding="json", schema_id=0)
    append = ChunkAppender(writer)
    assert not append.fast
    append.add(channel, 5, b"{}", 6, 7)
    writer.finish()
    messages = [m for _, _, m in make_reader(io.BytesIO(stream.getvalue())).iter_messages()]
    assert [(m.log_time, m.publish_time, m.sequence, m.data) for m in messages] == [
        (5, 6, 7, b"{}")
    ]


LZ4_ROUND_TRIP = """
import io, sys
from swarmd.recorder.messages import import_mcap_writer
mcap_writer = import_mcap_writer()
print("lz4 at import:", "lz4" in sys.modules)
stream = io.BytesIO()
writer = mcap_writer.Writer(stream, compression=mcap_writer.CompressionType.LZ4)
writer.start()
schema = writer.register_schema(name="s", encoding="jsonschema", data=b"{}")
channel = writer.register_channel(topic="/t", message_encoding="json", schema_id=schema)
writer.add_message(channel, log_time=1, data=b'{"x": 1}' * 100, publish_time=1)
writer.finish()
print("lz4 after a chunk:", "lz4.frame" in sys.modules)
from mcap.reader import make_reader
stream.seek(0)
reader = make_reader(stream)
print("chunk:", [c.compression for c in reader.get_summary().chunk_indexes])
print("data:", [m.data == b'{"x": 1}' * 100 for _, _, m in reader.iter_messages()])
"""


def test_mcap_writer_loads_lz4_only_for_an_lz4_chunk() -> None:
    import subprocess
    import sys
    from pathlib import Path

    out = subprocess.run(
        [sys.executable, "-c", LZ4_ROUND_TRIP],
        cwd=Path(__file__).resolve().parents[2],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout.splitlines()
    assert out == [
        "lz4 at import: False",
        "lz4 after a chunk: True",
        "chunk: ['lz4']",
        "data: [True]",
    ]
