"""swarmd.store: checksummed records, quarantine, group commits, retried writes, compaction.

Disk faults here are injected at the `os.write` call the store makes (the real full and
read-only disks, under a running daemon, are in tests/swarmd/test_disk_faults.py).
"""

from __future__ import annotations

import errno
import os
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from builders import dd_event

from protocol import codec
from protocol.models import Event, OperatorCommand, Region
from swarmd import store as store_module
from swarmd.security import generate_ca
from swarmd.signing import Signer, issue_signing_certificate
from swarmd.store import Record, Store, frame, scan

NOW = time.time()


def dd(event_id: str, x: float = 0.3, revision: int = 0) -> Event:
    return dd_event(event_id, x, revision, at=NOW)


def command(operator: str, revision: int = 0) -> OperatorCommand:
    return OperatorCommand(
        id=f"{operator}-{revision}",
        operator=operator,
        time=NOW,
        action="set",
        regions=(Region(points=((0.1, 0.1),)),),
        revision=revision,
    )


def opened(root: Path, **kwargs: float) -> Store:
    store = Store(root, **kwargs)  # type: ignore[arg-type]
    store.open()
    return store


def count_fsyncs(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    calls: list[int] = []
    real = os.fsync

    def fsync(fd: int) -> None:
        calls.append(fd)
        real(fd)

    monkeypatch.setattr(store_module.os, "fsync", fsync)
    return calls


def failing_writes(monkeypatch: pytest.MonkeyPatch, after_bytes: int = 0) -> Callable[[], None]:
    """Make the store's writes fail with ENOSPC after `after_bytes`; returns the undo."""
    real = os.write
    budget = [after_bytes]

    def write(fd: int, data: bytes | memoryview) -> int:
        if budget[0] <= 0:
            raise OSError(errno.ENOSPC, "No space left on device")
        n = real(fd, bytes(data)[: budget[0]])
        budget[0] -= n
        return n

    monkeypatch.setattr(store_module.os, "write", write)
    return lambda: monkeypatch.setattr(store_module.os, "write", real)


def test_round_trip_keeps_the_wire_bytes(tmp_path: Path) -> None:
    ca = generate_ca()
    issued = issue_signing_certificate(ca, "op", "operator")
    signed = Signer(issued.cert_pem, issued.key_pem).sign(dd("dd-signed"))
    store = opened(tmp_path)
    store.put_event(dd("dd-1"))
    store.put_event(dd("dd-signed"), signed)
    store.put_command(command("alice"))
    assert store.pending == 3
    assert store.flush()
    assert store.pending == 0
    loaded = opened(tmp_path).load()
    assert sorted(e.id for e in loaded.events) == ["dd-1", "dd-signed"]
    assert loaded.commands == [command("alice")]
    wires = {(r.kind, r.key): r.wire for r in loaded.records}
    assert wires[("event", "dd-signed")] == signed  # still signed, servable unchanged
    assert wires[("event", "dd-1")] == codec.encode(dd("dd-1"))
    served = store.record("event", "dd-signed")
    assert served is not None and served.wire == signed
    store.put_event(dd("dd-1", revision=1))
    queued = store.record("event", "dd-1")
    assert queued is not None and queued.wire == codec.encode(dd("dd-1", revision=1))
    assert store.record("command", "nobody") is None
    assert not loaded.quarantined and not loaded.needs_resync


def test_the_last_record_of_a_key_wins(tmp_path: Path) -> None:
    store = opened(tmp_path)
    for revision in range(5):
        assert store.save_event(dd("dd-1", revision=revision))
        assert store.save_command(command("alice", revision))
    loaded = opened(tmp_path).load()
    assert loaded.events == [dd("dd-1", revision=4)]
    assert loaded.commands == [command("alice", 4)]


def test_a_batch_costs_one_fsync(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    store = opened(tmp_path)
    calls = count_fsyncs(monkeypatch)
    assert store.save_many(
        Record("event", f"dd-{i}", codec.encode(dd(f"dd-{i}"))) for i in range(500)
    )
    # One fsync for the data, one for the folder because the segment file was new.
    assert len(calls) == 2, calls
    calls.clear()
    assert store.save_many(
        Record("event", f"dd-{i}", codec.encode(dd(f"dd-{i}", 0.4))) for i in range(500)
    )
    assert len(calls) == 1
    assert store.fsyncs == 2
    assert len(opened(tmp_path).load().events) == 500


def test_every_flipped_byte_is_caught_and_quarantined(tmp_path: Path) -> None:
    store = opened(tmp_path / "src")
    assert store.save_event(dd("dd-1"))
    (segment,) = (tmp_path / "src" / "journal").glob("*.log")
    good = segment.read_bytes()
    for index in range(len(good)):
        root = tmp_path / f"flip-{index}"
        (root / "journal").mkdir(parents=True)
        flipped = bytearray(good)
        flipped[index] ^= 0x01
        (root / "journal" / segment.name).write_bytes(bytes(flipped))
        loaded = opened(root).load()
        # Never a different event (a DD turned EE): the record is quarantined instead.
        assert loaded.events == [], index
        assert loaded.needs_resync and loaded.quarantined, index
        assert (root / "quarantine" / loaded.quarantined[0]).exists()


def test_one_corrupt_record_costs_only_itself(tmp_path: Path) -> None:
    store = opened(tmp_path)
    for name in ("dd-a", "dd-b", "dd-c"):
        assert store.save_event(dd(name))
    (segment,) = (tmp_path / "journal").glob("*.log")
    data = bytearray(segment.read_bytes())
    middle = data.find(b"dd-b") + 40
    data[middle] ^= 0x04
    segment.write_bytes(bytes(data))
    loaded = opened(tmp_path).load()
    assert sorted(e.id for e in loaded.events) == ["dd-a", "dd-c"]
    assert loaded.needs_resync
    # The load rewrote the journal without the bad bytes: the next start is clean.
    again = opened(tmp_path).load()
    assert sorted(e.id for e in again.events) == ["dd-a", "dd-c"]
    assert not again.quarantined


def test_a_failed_write_stays_pending_and_lands_later(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = opened(tmp_path, retry_interval=1.0)
    assert store.save_event(dd("dd-ok"))
    undo = failing_writes(monkeypatch, after_bytes=37)  # part of the batch lands, then ENOSPC
    store.put_event(dd("dd-late-1"))
    store.put_event(dd("dd-late-2"))
    assert not store.flush(now=100.0)
    assert store.pending == 2 and store.write_failures == 1
    assert store.last_error is not None and "No space left on device" in store.last_error
    assert not store.flush(now=100.5)  # within the retry interval: not even tried
    assert store.write_failures == 1
    assert not store.flush(now=101.2)
    assert store.write_failures == 2
    # What landed of the failed batch was taken back: the journal holds whole records only.
    assert [e.id for e in opened(tmp_path).load().events] == ["dd-ok"]
    undo()
    assert store.flush(now=102.5)
    assert store.pending == 0 and store.last_error is None
    loaded = opened(tmp_path).load()
    assert sorted(e.id for e in loaded.events) == ["dd-late-1", "dd-late-2", "dd-ok"]
    assert not loaded.quarantined


def test_a_torn_tail_is_skipped_and_new_records_go_to_a_fresh_segment(tmp_path: Path) -> None:
    store = opened(tmp_path)
    assert store.save_event(dd("dd-1"))
    (segment,) = (tmp_path / "journal").glob("*.log")
    torn = frame(Record("event", "dd-2", codec.encode(dd("dd-2"))))[:-5]
    with segment.open("ab") as f:
        f.write(torn)  # a crash in the middle of an append
    reopened = opened(tmp_path)
    loaded = reopened.load()
    assert [e.id for e in loaded.events] == ["dd-1"]
    assert reopened.save_event(dd("dd-3"))
    final = opened(tmp_path).load()
    assert sorted(e.id for e in final.events) == ["dd-1", "dd-3"]
    assert not final.quarantined


def test_compaction_keeps_the_live_records_only(tmp_path: Path) -> None:
    store = opened(tmp_path, compact_bytes=4096)
    for revision in range(200):
        assert store.save_event(dd("dd-1", revision=revision))
        assert store.save_event(dd("dd-2", x=0.6, revision=revision))
    journal = sum(p.stat().st_size for p in (tmp_path / "journal").glob("*.log"))
    assert journal <= 4096 + 2 * len(frame(Record("event", "dd-1", codec.encode(dd("dd-1")))))
    loaded = opened(tmp_path).load()
    assert sorted((e.id, e.revision) for e in loaded.events) == [("dd-1", 199), ("dd-2", 199)]


def test_an_earlier_versions_files_are_folded_into_the_journal(tmp_path: Path) -> None:
    (tmp_path / "events").mkdir()
    (tmp_path / "commands").mkdir()
    (tmp_path / "events" / "dd-old.msg").write_bytes(codec.encode(dd("dd-old")))
    (tmp_path / "events" / "dd-rot.msg").write_bytes(b"\x00rotten")
    (tmp_path / "commands" / "alice.msg").write_bytes(codec.encode(command("alice")))
    store = opened(tmp_path)
    loaded = store.load()
    assert [e.id for e in loaded.events] == ["dd-old"]
    assert loaded.commands == [command("alice")]
    assert loaded.quarantined == ["dd-rot.msg"]
    assert store.flush()
    assert not list((tmp_path / "events").glob("*.msg"))
    again = opened(tmp_path).load()
    assert [e.id for e in again.events] == ["dd-old"] and not again.quarantined


def test_scan_resynchronizes_after_garbage() -> None:
    a = frame(Record("event", "dd-a", codec.encode(dd("dd-a"))))
    b = frame(Record("command", "alice", codec.encode(command("alice"))))
    scanned = scan(b"junk" + a + b"\xf0SW" + b)
    assert [r.key for r in scanned.records] == ["dd-a", "alice"]
    assert [raw for _, raw in scanned.bad] == [b"junk", b"\xf0SW"]


def test_bad_records_are_refused_at_put(tmp_path: Path) -> None:
    store = opened(tmp_path)
    with pytest.raises(ValueError, match="record key"):
        store.put(Record("event", "", b"x"))
    with pytest.raises(ValueError, match="over"):
        store.put(Record("event", "dd-1", b"x" * 200_000))


def test_written_runs_between_the_write_and_the_fsync(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = opened(tmp_path)
    assert store.save_event(dd("dd-0"))  # the segment exists: one fsync per batch from here
    calls = count_fsyncs(monkeypatch)
    seen: list[tuple[int, bool, int]] = []

    def written() -> None:
        on_disk = ("event", "dd-1") in store_module.read_records(tmp_path)
        seen.append((len(calls), on_disk, store.pending))

    store.put_event(dd("dd-1"))
    assert store.flush(written=written)
    # Called once the bytes are in the journal, before its fsync; still pending until then.
    assert seen == [(0, True, 1)] and len(calls) == 1 and store.pending == 0
    # A write that fails calls nothing: what it would have let go waits for the retry.
    undo = failing_writes(monkeypatch)
    store.put_event(dd("dd-2"))
    assert not store.flush(now=10.0, written=written)
    assert len(seen) == 1 and store.pending == 1
    undo()
    assert store.flush(now=20.0, written=written)
    assert len(seen) == 2


def test_the_live_size_follows_the_records(tmp_path: Path) -> None:
    record = Record("event", "dd-1", codec.encode(dd("dd-1")))
    assert store_module.frame_size(record) == len(frame(record))
    store = opened(tmp_path, compact_bytes=1)
    for revision in range(50):
        assert store.save_event(dd("dd-1", revision=revision))
        assert store.save_event(dd("dd-2", x=0.6, revision=revision))
        live = sum(len(frame(r)) for r in store._live.values())
        assert store._live_bytes == live
        # Compacted whenever the journal grew past twice the live data.
        journal = sum(p.stat().st_size for p in (tmp_path / "journal").glob("*.log"))
        assert journal <= 2 * live
    reopened = opened(tmp_path)
    reopened.load()
    assert reopened._live_bytes == store._live_bytes


def test_a_journal_tail_reads_only_what_was_appended(tmp_path: Path) -> None:
    store = opened(tmp_path, compact_bytes=4096)
    tail = store_module.JournalTail(tmp_path)
    assert tail.read() == set()
    assert store.save_event(dd("dd-1"))
    assert tail.read() == {("event", "dd-1")}
    (segment,) = (tmp_path / "journal").glob("*.log")
    half = frame(Record("event", "dd-2", codec.encode(dd("dd-2"))))
    with segment.open("ab") as f:
        f.write(half[:10])  # an append in progress: not a record yet
    assert tail.read() == {("event", "dd-1")}
    with segment.open("ab") as f:
        f.write(half[10:])
    assert tail.read() == {("event", "dd-1"), ("event", "dd-2")}
    # Compaction replaces the segments: the tail follows, and forgets nothing it saw.
    for revision in range(1, 60):
        assert store.save_event(dd("dd-3", revision=revision))
    assert tail.read() == {("event", "dd-1"), ("event", "dd-2"), ("event", "dd-3")}
