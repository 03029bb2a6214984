"""Reads swarmd logs back: their header, snapshot and messages, also from files cut short."""

from __future__ import annotations

import json
import logging
import struct
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.models import Event, OperatorCommand, Zone
from swarmd.core import AgentCore, CoreInput, CoreSettings
from swarmd.errors import SwarmdError
from swarmd.recorder.format import (
    HEADER,
    READABLE_FORMATS,
    RECORD_TYPES,
    SUFFIX,
    settings_from_dict,
)
from swarmd.recorder.inputs import BATCHED_TOPICS, decode_batch, decode_input, is_input_topic
from swarmd.recorder.records import Record
from swarmd.recorder.snapshot import SNAPSHOT, SnapshotError, restore

log = logging.getLogger("swarmd.recorder")


class LogError(SwarmdError, ValueError):
    """A path that is not a readable swarmd log (or holds none); the message names it."""


@dataclass(frozen=True)
class Entry:
    log_time: int
    """Nanoseconds, wall clock, when the recorder wrote it."""
    topic: str
    data: bytes
    """The message as recorded (JSON)."""
    sequence: int = 0
    """The input sequence number it belongs to (mod 2**32, as MCAP stores it)."""

    def decode(self) -> Record:
        """The message as its record model (raises pydantic.ValidationError if invalid)."""
        return RECORD_TYPES[self.topic].model_validate_json(self.data)

    @property
    def is_input(self) -> bool:
        return is_input_topic(self.topic)

    def decode_input(self) -> tuple[int, CoreInput]:
        """(seq, input) of an input message (see `swarmd.recorder.inputs.decode_input`)."""
        return decode_input(self.topic, self.data)


@dataclass
class LogFile:
    """One recorded segment. `entries()` reads it through once, in file order; a file cut
    short (kill -9, power loss) reads up to its last whole chunk and sets `truncated`."""

    path: Path
    header: dict[str, str] = field(default_factory=dict)
    snapshot: bytes | None = None
    truncated: bool = False
    error: str | None = None

    @classmethod
    def open(cls, path: Path) -> LogFile:
        """Reads the file's header and snapshot.

        Raises:
            LogError: the file cannot be read, is not MCAP, or is no swarmd recording (the
                message names the path and what is wrong, in one line).
        """
        log_file = cls(Path(path))
        try:
            for _ in log_file._records(stop_at_data=True):
                pass
        except OSError as err:
            raise LogError(f"cannot read {path}: {err.strerror or err}") from None
        header = log_file.header
        if header.get("format") not in READABLE_FORMATS:
            if "format" in header:
                readable = ", ".join(repr(f) for f in READABLE_FORMATS)
                what = f"format {header['format']!r}; this code reads {readable}"
            elif log_file.error:
                what = f"not MCAP, or cut before its header: {log_file.error}"
            else:
                what = f"no {HEADER} metadata"
            raise LogError(f"{path}: not a swarmd recording ({what})")
        for key in ("agent", "run_id", "segment", "first_seq"):
            if key not in header or (key in ("segment", "first_seq") and not header[key].isdigit()):
                raise LogError(f"{path}: its {HEADER} has no valid {key!r}")
        return log_file

    @property
    def agent(self) -> str:
        return self.header["agent"]

    @property
    def run_id(self) -> str:
        return self.header["run_id"]

    @property
    def segment(self) -> int:
        return int(self.header["segment"])

    @property
    def recovered(self) -> bool:
        """The file was left unfinished by a crash and made complete at the next start."""
        return self.header.get("recovered") == "true"

    @property
    def first_seq(self) -> int:
        return int(self.header["first_seq"])

    def settings(self) -> CoreSettings:
        return settings_from_dict(json.loads(self.header["settings"]))

    def events(self) -> list[Event]:
        return [Event.model_validate_json(json.dumps(e)) for e in json.loads(self.header["events"])]

    def commands(self) -> list[OperatorCommand]:
        return [
            OperatorCommand.model_validate_json(json.dumps(c))
            for c in json.loads(self.header["commands"])
        ]

    def zones(self) -> list[Zone]:
        """The no-go zones at the segment's start (none in logs of earlier versions)."""
        return [
            Zone.model_validate_json(json.dumps(z))
            for z in json.loads(self.header.get("zones", "[]"))
        ]

    def config(self) -> dict[str, Any] | None:
        text = self.header.get("config", "")
        return json.loads(text) if text else None

    def build_core(self) -> AgentCore:
        """The core as it was when this segment began."""
        if self.segment == 0 and self.header.get("settings_exact") == "true":
            try:
                return AgentCore(self.settings(), self.events(), self.commands(), self.zones())
            except (TypeError, ValueError, KeyError) as err:
                log.warning(
                    "%s: cannot rebuild the core from the header (%s); using the snapshot",
                    self.path,
                    err,
                )
        if self.snapshot is None:
            raise SnapshotError(f"{self.path}: no snapshot to start from")
        return restore(self.snapshot)

    def entries(self) -> Iterator[Entry]:
        """The file's messages in file order; a batch message (``swarmd-mcap/3``) is split
        into the records it holds, so both layouts read the same.

        Raises:
            LogError: a batch message that is not a batch (the message names the file).
        """
        from mcap.records import Channel, Message

        channels: dict[int, str] = {}
        for record in self._records(stop_at_data=False):
            if isinstance(record, Message):
                topic = channels.get(record.channel_id)
                if topic is None:
                    continue
                inner = BATCHED_TOPICS.get(topic)
                if inner is None:
                    yield Entry(record.log_time, topic, record.data, record.sequence)
                    continue
                try:
                    batch = decode_batch(record.data)
                except ValueError as err:
                    raise LogError(
                        f"{self.path}: a {topic} message (sequence {record.sequence}) is "
                        f"not a batch: {err}"
                    ) from None
                for log_time, sequence, data in batch:
                    yield Entry(log_time, inner, data, sequence)
            elif isinstance(record, Channel):
                channels[record.id] = record.topic

    def _records(self, stop_at_data: bool) -> Iterable[Any]:
        from mcap.exceptions import EndOfFile, McapError
        from mcap.records import Attachment, Chunk, Footer, Metadata
        from mcap.stream_reader import StreamReader

        with self.path.open("rb") as stream:
            reader = StreamReader(stream, emit_chunks=stop_at_data)
            try:
                for record in reader.records:
                    if isinstance(record, Metadata) and record.name == HEADER:
                        self.header = dict(record.metadata)
                    elif isinstance(record, Attachment) and record.name == SNAPSHOT:
                        self.snapshot = record.data
                    elif stop_at_data and isinstance(record, Chunk | Footer):
                        return
                    else:
                        yield record
            except EndOfFile:
                self.truncated = True
            except (McapError, ValueError, OSError, struct.error, KeyError, IndexError) as err:
                # Anything the MCAP library raises on bytes that are not what they claim.
                self.truncated = True
                self.error = f"{type(err).__name__}: {err}"


def find_logs(paths: Iterable[Path]) -> list[Path]:
    """The files named, and the .mcap files anywhere inside the folders named: a record
    folder, a daemon's data folder, or a run's folder of data folders (``runs/X/daemons/``)."""
    out: list[Path] = []
    for path in paths:
        path = Path(path)
        if path.is_dir():
            out.extend(sorted(p for p in path.rglob(f"*{SUFFIX}") if p.is_file()))
        else:
            out.append(path)
    return out


def group_runs(paths: Sequence[Path]) -> list[list[LogFile]]:
    """The logs found in `paths` (see `find_logs`), one list of segments per robot's run,
    sorted by (agent, run id).

    Raises:
        LogError: no log found, or a file that is not a readable swarmd log.
    """
    files = find_logs(paths)
    if not files:
        raise LogError(f"no .mcap logs in {', '.join(str(p) for p in paths)}")
    runs: dict[tuple[str, str], list[LogFile]] = {}
    for path in files:
        log_file = LogFile.open(path)
        runs.setdefault((log_file.agent, log_file.run_id), []).append(log_file)
    return [runs[k] for k in sorted(runs)]
