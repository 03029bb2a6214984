"""Writes one core's log as MCAP segments: opening, flushing, rotating and pruning files."""

from __future__ import annotations

import contextlib
import json
import logging
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING

from swarmd.core import AgentCore
from swarmd.inputs import Received
from swarmd.recorder.encoder import RecordEncoder
from swarmd.recorder.format import (
    CHUNK_SIZE,
    FORMAT,
    HEADER,
    SUFFIX,
    code_version,
    register_channels,
    settings_from_dict,
    settings_to_dict,
)
from swarmd.recorder.inputs import (
    BATCHED_TOPICS,
    TOPIC_RECEIVED_BATCH,
    encode_batch,
    encode_received,
)
from swarmd.recorder.messages import ChunkAppender, import_mcap_writer
from swarmd.recorder.repair import recover_unfinished
from swarmd.recorder.snapshot import SNAPSHOT, SNAPSHOT_MEDIA_TYPE, snapshot

if TYPE_CHECKING:
    from mcap.writer import Writer

    from swarmd.config import DaemonConfig

log = logging.getLogger("swarmd.recorder")

FLUSH_INTERVAL_S = 1.0
COMPRESSIONS = ("zstd", "lz4", "none")
COMPRESSION = "zstd"
"""Chunk compression (`swarmctl bench recorder --compression` compares them); zstd at
`messages.ZSTD_LEVEL`, through one compressor per thread (`messages.ReusedZstd`)."""
BATCH_MAX = 256
"""Received records held for one batch message at most (a tick's are normally far fewer)."""
BATCH_OF = {inner: batch for batch, inner in BATCHED_TOPICS.items()}
"""Channel -> the batch channel its records are written to."""
SEGMENT_S = 30.0
"""A segment is finished (a complete MCAP file) after this long, so a crash leaves at most
this much in an unfinished file, which the next start recovers (`repair.recover_unfinished`)."""


def new_run_id() -> str:
    now = time.time()
    stamp = time.strftime("%Y%m%dT%H%M%S", time.gmtime(now))
    return f"{stamp}{int(now % 1 * 1000):03d}Z-{os.getpid()}"


def segment_name(agent: str, run_id: str, segment: int) -> str:
    return f"{agent}_{run_id}_{segment:04d}{SUFFIX}"


class McapRecorder(RecordEncoder):
    """Records one core's inputs and results to `directory` (see the module docstring).

    Build it right after the core and before the first feed: the core's state then is what
    segment 0 records as its start.
    """

    def __init__(
        self,
        directory: Path,
        core: AgentCore,
        *,
        config_json: str = "",
        max_bytes: int = 64 * 1024 * 1024,
        keep: int = 8,
        flush_interval: float = FLUSH_INTERVAL_S,
        segment_s: float = SEGMENT_S,
        chunk_size: int = CHUNK_SIZE,
        compression: str = COMPRESSION,
        clock: Callable[[], int] = time.time_ns,
    ) -> None:
        super().__init__(core)
        self.directory = Path(directory)
        self.clock = clock
        self.config_json = config_json
        self.max_bytes = max_bytes
        self.keep = max(1, keep)
        self.flush_interval = flush_interval
        self.segment_s = segment_s
        self.chunk_size = chunk_size
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression must be one of {COMPRESSIONS}, got {compression!r}")
        self.compression = compression
        self.flushed_seq = 0
        """Inputs numbered below this are on disk in complete chunks (readable after a crash)."""
        self.recovered: list[Path] = []
        """Files a crashed run left unfinished, made complete at this start."""
        self.run_id = new_run_id()
        self.segment = -1
        self.path: Path | None = None
        self.files_written: list[Path] = []
        self._stream: IO[bytes] | None = None
        self._writer: Writer | None = None
        self._append: ChunkAppender | None = None
        """Adds messages to the writer's open chunk (`swarmd.recorder.messages`)."""
        self._channels: dict[str, int] = {}
        self._batch: list[tuple[int, int, bytes | Received]] = []
        """Received records not yet written: (log time, input number, record), the record
        as its bytes or as the input itself, encoded when the batch is written."""
        self._batch_topic = ""
        self._last_flush = time.monotonic()
        self._segment_started = time.monotonic()
        self._settings_json = json.dumps(settings_to_dict(core.settings))
        try:
            exact = settings_from_dict(json.loads(self._settings_json)) == core.settings
        except (TypeError, ValueError, KeyError):
            exact = False
        self._settings_exact = exact
        if not exact:
            log.warning(
                "recorder: core settings do not round-trip through JSON; replay will "
                "start from the snapshot"
            )
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            self.recovered = recover_unfinished(self.directory, f"{core.settings.agent}_")
            self._open_segment()
        except Exception as err:
            self.fail(err)

    @classmethod
    def for_daemon(cls, config: DaemonConfig, core: AgentCore) -> McapRecorder:
        return cls(
            config.data_dir / "record",
            core,
            config_json=config.model_dump_json(),
            max_bytes=config.record.max_bytes,
            keep=config.record.keep,
        )

    @property
    def active(self) -> bool:
        return self._writer is not None

    def flush(self) -> None:
        if self._writer is None:
            return
        try:
            self._write_batch()
            self._writer.flush()
            self._last_flush = time.monotonic()
            self.flushed_seq = self.seq
        except Exception as err:
            self.fail(err)

    # -- files --------------------------------------------------------------------------------

    def emit(self, topic: str, data: bytes, seq: int) -> None:
        assert self._writer is not None
        now = self.clock()
        batch_topic = BATCH_OF.get(topic)
        if batch_topic is not None:
            # Held until the next other message (the tick's input at the latest), so the
            # file holds every message in the order emitted, and a tick costs a bounded
            # number of MCAP messages however many peers it heard.
            if self._batch and batch_topic != self._batch_topic:
                self._write_batch()
            self._batch_topic = batch_topic
            self._batch.append((now, seq, data))
            if len(self._batch) >= BATCH_MAX:
                self._write_batch()
            return
        if self._batch:
            self._write_batch()
        assert self._append is not None
        self._append.add(self._channels[topic], now, data, now, seq & 0xFFFFFFFF)

    def emit_received(self, seq: int, item: Received) -> None:
        # The common case, most of a tick's calls: held as it is, encoded with the batch.
        if self._batch and self._batch_topic != TOPIC_RECEIVED_BATCH:
            self._write_batch()
        self._batch_topic = TOPIC_RECEIVED_BATCH
        batch = self._batch
        batch.append((self.clock(), seq, item))
        if len(batch) >= BATCH_MAX:
            self._write_batch()

    def _write_batch(self) -> None:
        """Writes the held records as one message (log time and sequence of the first)."""
        batch, self._batch = self._batch, []
        if not batch or self._append is None:
            return
        packer = self._packer
        records = [
            (
                now,
                seq & 0xFFFFFFFF,
                record if isinstance(record, bytes) else encode_received(seq, record, packer),
            )
            for now, seq, record in batch
        ]
        self._append.add(
            self._channels[self._batch_topic],
            records[0][0],
            encode_batch(records, packer),
            records[-1][0],
            records[0][1],
        )

    def after_result(self) -> None:
        now = time.monotonic()
        if now - self._last_flush < self.flush_interval:
            return
        assert self._writer is not None and self._stream is not None
        self._write_batch()
        self._writer.flush()
        self._last_flush = now
        self.flushed_seq = self.seq
        if self._stream.tell() >= self.max_bytes or now - self._segment_started >= self.segment_s:
            self._close_segment()
            self._open_segment()

    def stop(self) -> None:
        self._close_segment()

    def header(self) -> dict[str, str]:
        settings = self.core.settings
        version = code_version()
        return {
            "format": FORMAT,
            "agent": settings.agent,
            "swarm": settings.swarm,
            "run_id": self.run_id,
            "segment": str(self.segment),
            "first_seq": str(self.seq),
            "started": repr(time.time()),
            "version": version["version"],
            "git": version["git"],
            "source": version["source"],
            "python": version["python"],
            "numpy": version["numpy"],
            "config": self.config_json,
            "settings": self._settings_json,
            "settings_exact": "true" if self._settings_exact else "false",
            "events": json.dumps([e.model_dump(mode="json") for e in self.core.events.all()]),
            "commands": json.dumps(
                [c.model_dump(mode="json") for c in self.core.commands.latest()]
            ),
            "zones": json.dumps([z.model_dump(mode="json") for z in self.core.zones.all()]),
            "phi_revision": str(self.core.phi_revision),
            "snapshot": SNAPSHOT,
        }

    def _open_segment(self) -> None:
        import_mcap_writer()  # without lz4 until an LZ4 chunk is written
        from mcap.writer import CompressionType, Writer

        self.segment += 1
        path = self.directory / segment_name(self.core.settings.agent, self.run_id, self.segment)
        stream = path.open("wb")
        kind = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4}
        writer = Writer(
            stream,
            chunk_size=self.chunk_size,
            compression=kind.get(self.compression, CompressionType.NONE),
        )
        writer.start(profile="", library=f"swarmd {code_version()['version']}")
        header = self.header()
        try:
            state: bytes | None = snapshot(self.core)
        except Exception as err:
            # Segment 0 still replays from its header; later segments then need the chain.
            log.warning(
                "recorder: cannot snapshot the core (%s); segment %d has no snapshot",
                err,
                self.segment,
            )
            state = None
            header["snapshot"] = ""
        writer.add_metadata(HEADER, header)
        if state is not None:
            now = time.time_ns()
            writer.add_attachment(
                create_time=now,
                log_time=now,
                name=SNAPSHOT,
                media_type=SNAPSHOT_MEDIA_TYPE,
                data=state,
            )
        self._channels = register_channels(writer)
        stream.flush()
        self._stream, self._writer, self.path = stream, writer, path
        self._append = ChunkAppender(writer)
        self.files_written.append(path)
        self._last_flush = self._segment_started = time.monotonic()
        self._prune()

    def _close_segment(self) -> None:
        self._write_batch()
        writer, stream = self._writer, self._stream
        self._writer = self._stream = None
        self._append = None
        if writer is not None:
            writer.finish()
        if stream is not None:
            stream.close()

    def _prune(self) -> None:
        """Removes this agent's oldest logs beyond `keep` * `max_bytes` bytes in all."""
        mine = sorted(self.directory.glob(f"{self.core.settings.agent}_*{SUFFIX}"), reverse=True)
        budget = self.keep * self.max_bytes
        total = 0
        for path in mine:
            try:
                total += path.stat().st_size
            except OSError:
                continue
            if total > budget and path != self.path:
                try:
                    path.unlink()
                except OSError as err:
                    log.warning("recorder: cannot remove old log %s: %s", path, err)

    def fail(self, err: Exception) -> None:
        super().fail(err)
        self._batch = []
        stream = self._stream
        self._writer = self._stream = None
        self._append = None
        if stream is not None:
            with contextlib.suppress(Exception):
                stream.close()
