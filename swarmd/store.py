"""The event and command store on disk: a checksummed journal written in group commits.

Records are appended to `journal/<n>.log`; each is framed as

    magic b"\\xf0SWR" | kind (1: event, 2: command, 3: zone) | key length (1)
    | payload length (4, BE) | CRC-32 of everything after it (4) | key (UTF-8) | payload

where the payload is the message's wire bytes as received (a signed envelope stays signed,
so the store can serve it to late joiners unchanged) and the key is the event id, the
operator or the zone id. The last record of a key wins. The CRC covers kind, lengths, key
and payload: a flipped byte is found on load, and the record is quarantined (its bytes copied to
`quarantine/`) and reported (`LoadReport.quarantined`, `needs_resync`) so the daemon asks
its peers for what it lost, instead of a DD silently turning into an EE.

Writes are group commits: `put` queues a record (a newer record of the same key replaces a
queued one), `flush` appends everything queued and fsyncs once. A flush that fails (full or
read-only disk) truncates what it appended, keeps every record queued and is retried by
the next `flush` after `retry_interval` seconds, until it lands: an event that arrived
while the disk was full is written once space returns. When the journal grows past
`compact_bytes` and twice the live data, `flush` rewrites the live records into a new
segment and removes the old ones (a crash in between leaves both, which load the same).

Stores of earlier versions (one file per item, `events/<id>.msg`, `commands/<op>.msg`)
are read on load and folded into the journal by the first flush.
"""

from __future__ import annotations

import contextlib
import logging
import os
import struct
import threading
import time
import zlib
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, Literal

from protocol import codec
from protocol.models import Event, OperatorCommand, Zone
from protocol.signed import MAX_SIGNED_BYTES, unwrap
from swarmd.errors import DeploymentError

log = logging.getLogger("swarmd.store")

RecordKind = Literal["event", "command", "zone"]

MAGIC: Final = b"\xf0SWR"
_KIND_CODES: Final[dict[RecordKind, int]] = {"event": 1, "command": 2, "zone": 3}
_MODELS: Final[dict[RecordKind, type[Event] | type[OperatorCommand] | type[Zone]]] = {
    "event": Event,
    "command": OperatorCommand,
    "zone": Zone,
}
_KINDS_BY_CODE: Final[dict[int, RecordKind]] = {v: k for k, v in _KIND_CODES.items()}
_HEADER: Final = struct.Struct(">4sBBII")  # magic, kind, key length, payload length, crc
_MAX_KEY: Final = 64

COMPACT_BYTES: Final = 4 * 1024 * 1024
"""Journal size past which a flush compacts (when the journal is also twice the live data)."""

RETRY_INTERVAL_S: Final = 1.0
"""How long after a failed flush the next one tries the disk again."""


class StoreError(DeploymentError, OSError):
    """The data directory cannot be used; the message says which path and why."""


@dataclass(frozen=True)
class Record:
    """One stored item: its kind, key (event id or operator) and wire bytes."""

    kind: RecordKind
    key: str
    wire: bytes


@dataclass
class LoadReport:
    events: list[Event] = field(default_factory=list)
    commands: list[OperatorCommand] = field(default_factory=list)
    zones: list[Zone] = field(default_factory=list)
    records: list[Record] = field(default_factory=list)
    """The live records in the order of `events`, `commands` then `zones`, wire bytes as stored
    (for a daemon that re-admits them through its signature check)."""
    quarantined: list[str] = field(default_factory=list)
    """Names of the quarantine files made by this load (corrupt records, foreign files)."""

    @property
    def needs_resync(self) -> bool:
        """Something stored was lost to corruption: ask the peers for events and commands."""
        return bool(self.quarantined)


def frame(record: Record) -> bytes:
    """The journal bytes of one record (header, key, payload)."""
    key = record.key.encode("utf-8")
    if not 0 < len(key) <= _MAX_KEY:
        raise ValueError(f"record key must be 1-{_MAX_KEY} bytes, got {record.key!r}")
    if len(record.wire) > MAX_SIGNED_BYTES:
        raise ValueError(f"record payload is {len(record.wire)} bytes, over {MAX_SIGNED_BYTES}")
    kind = _KIND_CODES[record.kind]
    crc = _crc(kind, key, record.wire)
    return _HEADER.pack(MAGIC, kind, len(key), len(record.wire), crc) + key + record.wire


def frame_size(record: Record) -> int:
    """The length of `frame(record)`, without building it (no checksum to compute)."""
    return _HEADER.size + len(record.key.encode("utf-8")) + len(record.wire)


def _crc(kind: int, key: bytes, payload: bytes) -> int:
    head = struct.pack(">BBI", kind, len(key), len(payload))
    return zlib.crc32(payload, zlib.crc32(key, zlib.crc32(head)))


@dataclass(frozen=True)
class _Scanned:
    records: list[Record]
    bad: list[tuple[int, bytes]]  # (offset, raw bytes) of what could not be trusted


def scan(data: bytes) -> _Scanned:
    """Split journal bytes into records, and the byte ranges that fail their checks.

    After a bad range the scan resumes at the next magic, so one flipped byte costs one
    record, not the rest of the segment.
    """
    records: list[Record] = []
    bad: list[tuple[int, bytes]] = []
    offset, size = 0, len(data)
    while offset < size:
        record, length = _parse_at(data, offset)
        if record is not None:
            records.append(record)
            offset += length
            continue
        following = data.find(MAGIC, offset + 1)
        end = size if following < 0 else following
        bad.append((offset, data[offset:end]))
        offset = end
    return _Scanned(records, bad)


def _parse_at(data: bytes, offset: int) -> tuple[Record | None, int]:
    if len(data) - offset < _HEADER.size:
        return None, 0
    magic, kind, key_len, payload_len, crc = _HEADER.unpack_from(data, offset)
    if magic != MAGIC or kind not in _KINDS_BY_CODE or not 0 < key_len <= _MAX_KEY:
        return None, 0
    if payload_len > MAX_SIGNED_BYTES:
        return None, 0
    start = offset + _HEADER.size
    end = start + key_len + payload_len
    if end > len(data):
        return None, 0
    key, payload = data[start : start + key_len], data[start + key_len : end]
    if _crc(kind, key, payload) != crc:
        return None, 0
    try:
        name = key.decode("utf-8")
    except UnicodeDecodeError:
        return None, 0
    return Record(_KINDS_BY_CODE[kind], name, payload), end - offset


def _decode(record: Record) -> Event | OperatorCommand | Zone | None:
    """The record's message if it decodes and belongs under its key, else None."""
    try:
        message = codec.decode(unwrap(record.wire), _MODELS[record.kind])
    except codec.DecodeError:
        return None
    key = message.operator if isinstance(message, OperatorCommand) else message.id
    return message if key == record.key else None


class Store:
    def __init__(
        self,
        root: Path,
        *,
        compact_bytes: int = COMPACT_BYTES,
        retry_interval: float = RETRY_INTERVAL_S,
    ) -> None:
        self.root = root
        self.journal_dir = root / "journal"
        self.events_dir = root / "events"  # earlier versions' layout, read on load
        self.commands_dir = root / "commands"
        self.quarantine_dir = root / "quarantine"
        self.compact_bytes = compact_bytes
        self.retry_interval = retry_interval
        self.write_failures = 0
        """Flushes that failed (each is retried)."""
        self.fsyncs = 0
        """fsync calls made by flushes and compactions (one per successful batch)."""
        self.last_sync_s = 0.0
        """How long the last batch's write and fsync took (seconds, monotonic)."""
        self.last_error: str | None = None
        self._pending: dict[tuple[RecordKind, str], Record] = {}
        self._live: dict[tuple[RecordKind, str], Record] = {}
        self._segment = 1
        self._segment_size = 0  # bytes of whole records in the current segment
        self._journal_bytes = 0
        self._live_bytes = 0  # sum of frame_size over `_live`, kept as records change
        self._retry_at: float | None = None
        self._legacy: list[Path] = []
        # One flush at a time (a writer thread's and the loop's before a reply), and `put`
        # against a flush taking back what it wrote: a record put meanwhile stays queued.
        self._flush_lock = threading.RLock()
        self._pending_lock = threading.Lock()

    # -- start ---------------------------------------------------------------------------

    def open(self) -> None:
        """Create the folders and prove the directory is writable, or raise StoreError."""
        try:
            for folder in (self.root, self.journal_dir):
                folder.mkdir(parents=True, exist_ok=True)
            probe = self.root / ".write-probe"
            with probe.open("wb") as f:
                f.write(b"ok")
                f.flush()
                os.fsync(f.fileno())
            probe.unlink()
        except OSError as err:
            raise StoreError(
                f"data directory {self.root} is not usable: {err.strerror or err}"
            ) from None
        for folder in (self.events_dir, self.commands_dir, self.journal_dir):
            for stale in folder.glob("*.tmp"):
                with contextlib.suppress(OSError):
                    stale.unlink()

    def load(self) -> LoadReport:
        """Read the journal (and an earlier version's files); quarantine what fails."""
        report = LoadReport()
        messages: dict[tuple[RecordKind, str], Event | OperatorCommand | Zone] = {}
        for number, path in self._segments():
            try:
                data = path.read_bytes()
            except OSError as err:
                log.error("store: cannot read %s (%s)", path, err.strerror or err)
                data = b""
            scanned = scan(data)
            for offset, raw in scanned.bad:
                self._quarantine(f"{path.stem}@{offset}.bad", raw, report)
            for record in scanned.records:
                message = _decode(record)
                if message is None:
                    self._quarantine(f"{path.stem}-{record.key}.bad", record.wire, report)
                    continue
                self._set_live(record)
                messages[(record.kind, record.key)] = message
            self._journal_bytes += len(data)
            # Append after the last whole record; a torn or corrupt tail gets a fresh
            # segment, so new records never follow bytes that fail their checks.
            last_bad = scanned.bad[-1] if scanned.bad else None
            torn = last_bad is not None and last_bad[0] + len(last_bad[1]) == len(data)
            self._segment, self._segment_size = (number + 1, 0) if torn else (number, len(data))
        self._load_legacy(report, messages)
        for key in self._live:
            message = messages[key]
            if isinstance(message, Event):
                report.events.append(message)
            elif isinstance(message, Zone):
                report.zones.append(message)
            else:
                report.commands.append(message)
        report.records = [r for kind in _KIND_CODES for r in self._live.values() if r.kind == kind]
        if report.quarantined:
            log.error(
                "store: %d corrupt records quarantined; asking peers for them again",
                len(report.quarantined),
            )
            self.compact()  # so the next start does not meet the same bad bytes
        return report

    def _segments(self) -> list[tuple[int, Path]]:
        found = []
        for path in self.journal_dir.glob("*.log"):
            if path.stem.isdigit():
                found.append((int(path.stem), path))
        return sorted(found)

    def _load_legacy(
        self,
        report: LoadReport,
        messages: dict[tuple[RecordKind, str], Event | OperatorCommand | Zone],
    ) -> None:
        for kind, folder in (("event", self.events_dir), ("command", self.commands_dir)):
            for path in sorted(folder.glob("*.msg")):
                try:
                    data = path.read_bytes()
                except OSError:
                    data = b""
                record = Record(kind, path.stem, data)  # type: ignore[arg-type]
                message = _decode(record) if data else None
                if message is None:
                    self._quarantine(path.name, data, report)
                    with contextlib.suppress(OSError):
                        path.unlink()
                    continue
                key = (record.kind, record.key)
                if key not in self._live:
                    self._set_live(record)
                    self._pending[key] = record
                    messages[key] = message
                self._legacy.append(path)

    def _quarantine(self, name: str, raw: bytes, report: LoadReport) -> None:
        report.quarantined.append(name)
        log.error("store: %s fails its checks; quarantined", name)
        with contextlib.suppress(OSError):
            self.quarantine_dir.mkdir(exist_ok=True)
            (self.quarantine_dir / name).write_bytes(raw)

    # -- writing -------------------------------------------------------------------------

    def record(self, kind: RecordKind, key: str) -> Record | None:
        """The newest record of a key, queued or durable: the wire bytes to serve a late
        joiner (a signed envelope as its originator signed it)."""
        return self._pending.get((kind, key)) or self._live.get((kind, key))

    @property
    def pending(self) -> int:
        """Records queued and not yet durable."""
        return len(self._pending)

    def put(self, record: Record) -> None:
        """Queue a record for the next flush (replacing a queued one of the same key)."""
        frame(record)  # validates key and size now, not at flush
        with self._pending_lock:
            self._pending[(record.kind, record.key)] = record

    def put_event(self, event: Event, wire: bytes | None = None) -> None:
        """Queue an event; `wire` is the bytes as received (default: `codec.encode`)."""
        self.put(Record("event", event.id, codec.encode(event) if wire is None else wire))

    def put_command(self, command: OperatorCommand, wire: bytes | None = None) -> None:
        """Queue an operator's command; `wire` as for `put_event`."""
        data = codec.encode(command) if wire is None else wire
        self.put(Record("command", command.operator, data))

    def put_zone(self, zone: Zone, wire: bytes | None = None) -> None:
        """Queue a no-go zone; `wire` as for `put_event`."""
        self.put(Record("zone", zone.id, codec.encode(zone) if wire is None else wire))

    def save_many(self, records: Iterable[Record], now: float | None = None) -> bool:
        """Queue `records` and flush them as one batch; see `flush`."""
        for record in records:
            self.put(record)
        return self.flush(now)

    def save_event(self, event: Event, wire: bytes | None = None) -> bool:
        self.put_event(event, wire)
        return self.flush()

    def save_command(self, command: OperatorCommand, wire: bytes | None = None) -> bool:
        self.put_command(command, wire)
        return self.flush()

    def flush(self, now: float | None = None, written: Callable[[], object] | None = None) -> bool:
        """Append every queued record and fsync once; True when that batch landed (or
        nothing was queued).

        `written`, if given, is called once the batch's bytes are written and before the
        fsync; not at all if the write fails. Records count as stored (`pending` drops
        them) only after the fsync.

        Safe to call from a writer thread while another thread `put`s: a record put during
        the flush (even a newer one of a key in the batch) stays queued for the next. Two
        flushes never overlap.

        On failure the records stay queued, the error is counted (`write_failures`) and
        kept in `last_error`, and with `now` (monotonic seconds) the next attempt waits
        until `retry_interval` has passed. Never raises for a disk fault.
        """
        with self._flush_lock:
            if not self._pending:
                return True
            if now is not None and self._retry_at is not None and now < self._retry_at:
                return False
            with self._pending_lock:
                batch = list(self._pending.items())
            data = b"".join(frame(r) for _, r in batch)
            path = self._segment_path(self._segment)
            try:
                self._append(path, data, written)
            except OSError as err:
                self.write_failures += 1
                message = f"cannot write {path}: {err.strerror or err}"
                if message != self.last_error:
                    log.error("store: %s (%d records kept, retrying)", message, len(batch))
                self.last_error = message
                self._retry_at = None if now is None else now + self.retry_interval
                return False
            if self.last_error is not None:
                log.info("store: writes land again (%d records written)", len(batch))
            self.last_error = None
            self._retry_at = None
            self._segment_size += len(data)
            self._journal_bytes += len(data)
            for _, record in batch:
                self._set_live(record)
            with self._pending_lock:
                for key, record in batch:
                    if self._pending.get(key) is record:
                        del self._pending[key]
            self._drop_legacy()
            self._maybe_compact()
            return True

    @property
    def failing(self) -> bool:
        """The last flush failed (its records are kept and retried)."""
        return self.last_error is not None

    def _segment_path(self, number: int) -> Path:
        return self.journal_dir / f"{number:08d}.log"

    def _append(self, path: Path, data: bytes, written: Callable[[], object] | None = None) -> None:
        # Opened per batch: a disk remounted read-only under us must refuse the write, not
        # take it through a descriptor opened earlier.
        created = not path.exists()
        fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o644)
        try:
            try:
                started = time.monotonic()
                os.lseek(fd, self._segment_size, os.SEEK_SET)
                _write_all(fd, data)
                if written is not None:
                    written()
                os.fsync(fd)
                self.fsyncs += 1
                self.last_sync_s = time.monotonic() - started
            except OSError:
                # Take back what part of the batch landed, so the next record follows
                # whole ones; if even that fails, the next load skips the torn bytes.
                with contextlib.suppress(OSError):
                    os.ftruncate(fd, self._segment_size)
                raise
        finally:
            os.close(fd)
        if created:
            self._sync_dir()

    def _sync_dir(self) -> None:
        dir_fd = os.open(self.journal_dir, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)

    def _drop_legacy(self) -> None:
        for path in self._legacy:
            with contextlib.suppress(OSError):
                path.unlink()
        self._legacy.clear()

    def _set_live(self, record: Record) -> None:
        key = (record.kind, record.key)
        previous = self._live.get(key)
        if previous is not None:
            self._live_bytes -= frame_size(previous)
        self._live[key] = record
        self._live_bytes += frame_size(record)

    def _maybe_compact(self) -> None:
        # O(1) per flush: summing the live records' frames at every flush cost a flood of
        # 26,000 events tens of ms per group commit (a CRC per record).
        if self._journal_bytes > max(self.compact_bytes, 2 * self._live_bytes):
            self.compact()

    def compact(self) -> bool:
        """Rewrite the live records into a new segment and remove the old ones.

        Also drops corrupt bytes (already quarantined) from the journal. False, with the
        journal left as it was, if the disk refuses.
        """
        with self._flush_lock:
            return self._compact()

    def _compact(self) -> bool:
        old = self._segments()
        number = self._segment + 1
        path = self._segment_path(number)
        data = b"".join(frame(r) for r in self._live.values())
        try:
            fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            try:
                _write_all(fd, data)
                os.fsync(fd)
                self.fsyncs += 1
            finally:
                os.close(fd)
            self._sync_dir()
        except OSError as err:
            # Not a loss: the old segments still hold everything. Try again next flush.
            log.warning("store: compaction failed (%s); keeping the journal", err.strerror)
            with contextlib.suppress(OSError):
                path.unlink()
            return False
        for _, segment in old:
            with contextlib.suppress(OSError):
                segment.unlink()
        with contextlib.suppress(OSError):
            self._sync_dir()
        self._segment, self._segment_size, self._journal_bytes = number, len(data), len(data)
        return True


def _write_all(fd: int, data: bytes) -> None:
    view = memoryview(data)
    while view:
        view = view[os.write(fd, view) :]


def read_records(root: Path) -> dict[tuple[RecordKind, str], Record]:
    """The live records of the journal under `root`, read only (for tools and tests).

    Writes nothing and quarantines nothing, so it is safe beside a running daemon: bytes
    that fail their checks (such as a record being appended right now) are skipped.
    """
    live: dict[tuple[RecordKind, str], Record] = {}
    for path in sorted((root / "journal").glob("*.log")):
        if not path.stem.isdigit():
            continue
        try:
            data = path.read_bytes()
        except OSError:
            continue
        for record in scan(data).records:
            live[(record.kind, record.key)] = record
    return live


class JournalTail:
    """The keys of the records in the journal under `root`, read incrementally: each `read`
    reads only the bytes appended since the last (for a tool polling a running daemon's
    store every millisecond, where `read_records` would rescan every segment).

    Read only, like `read_records`. A record being appended right now is read whole by a
    later call; a segment that shrinks or vanishes (compaction) is read again from the start.
    """

    def __init__(self, root: Path) -> None:
        self.journal_dir = root / "journal"
        self.keys: set[tuple[RecordKind, str]] = set()
        self._offsets: dict[Path, int] = {}

    def read(self) -> set[tuple[RecordKind, str]]:
        """Every (kind, key) seen in the journal so far (never forgets one)."""
        try:
            paths = sorted(p for p in self.journal_dir.glob("*.log") if p.stem.isdigit())
        except OSError:
            return self.keys
        for path in paths:
            offset = self._offsets.get(path, 0)
            try:
                size = path.stat().st_size
                if size == offset:
                    continue
                if size < offset:
                    offset = 0
                with path.open("rb") as f:
                    f.seek(offset)
                    data = f.read()
            except OSError:
                continue
            scanned = scan(data)
            for record in scanned.records:
                self.keys.add((record.kind, record.key))
            end = len(data)
            if scanned.bad and scanned.bad[-1][0] + len(scanned.bad[-1][1]) == end:
                end = scanned.bad[-1][0]  # a torn tail: read again once it is whole
            self._offsets[path] = offset + end
        return self.keys
