"""The store's writer thread: held puts leave only after the sync that covers them, in
order; a slow disk never blocks the caller; a refusing disk holds nothing."""

from __future__ import annotations

import threading
import time
from pathlib import Path
from typing import Any

import pytest

from swarmd.store import Record, Store, read_records
from swarmd.store_writer import StoreWriter


def wait_for(condition: Any, what: str, timeout: float = 30.0) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.005)


def a_record(n: int) -> Record:
    return Record("event", f"ev{n}", b"x" * 40 + str(n).encode())


@pytest.fixture
def store(tmp_path: Path) -> Store:
    s = Store(tmp_path / "data")
    s.open()
    s.load()
    return s


def test_held_puts_leave_after_the_fsync_that_covers_them_in_order(
    store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    released: list[Any] = []
    on_disk_at_release: list[set[str]] = []

    def release(puts: list[Any]) -> None:
        on_disk_at_release.append({key for _, key in read_records(store.root)})
        released.extend(puts)

    writer = StoreWriter(store, release)
    try:
        gate = threading.Event()
        real_append = store._append

        def slow_append(*args: Any) -> None:
            gate.wait(30.0)
            real_append(*args)

        monkeypatch.setattr(store, "_append", slow_append)
        store.put(a_record(1))
        assert writer.hold(["state-1"])  # the record is queued: the put waits
        writer.request()
        store.put(a_record(2))
        assert writer.hold(["state-2"])
        time.sleep(0.05)
        assert released == []  # the disk has not synced yet
        gate.set()
        wait_for(lambda: len(released) == 2, "both held puts")
        assert released == ["state-1", "state-2"]
        assert {"ev1"} <= on_disk_at_release[0]
        assert {"ev1", "ev2"} <= on_disk_at_release[-1]
        assert writer.wait_idle(30.0) and store.pending == 0
        # Nothing waiting for the disk: a put may leave at once.
        assert not writer.hold(["state-3"])
    finally:
        writer.close()


def test_a_slow_disk_never_blocks_the_caller_and_held_puts_are_bounded(
    store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    released: list[Any] = []
    writer = StoreWriter(store, released.extend, limit=10)
    gate = threading.Event()
    real_append = store._append

    def stuck_append(*args: Any) -> None:
        gate.wait(30.0)
        real_append(*args)

    monkeypatch.setattr(store, "_append", stuck_append)
    try:
        store.put(a_record(0))
        writer.request()
        wait_for(lambda: not writer.idle() and writer._busy, "the writer to start its sync")
        start = time.monotonic()
        for n in range(1, 30):
            store.put(a_record(n))  # the loop keeps admitting while the disk is stuck
            assert writer.hold([f"state-{n}"])
            writer.request()
        assert time.monotonic() - start < 5.0  # returned at once each time (generous)
        assert writer.held <= 10 and writer.dropped == 29 - writer.held
        gate.set()
        assert writer.wait_idle(30.0)
        kept = [f"state-{n}" for n in range(30 - writer.held - len(released), 30)]
        assert released == kept[-len(released) :]  # the newest, in order
        assert {key for _, key in read_records(store.root)} == {f"ev{n}" for n in range(30)}
    finally:
        gate.set()
        writer.close()


def test_a_refusing_disk_holds_nothing_and_is_retried(
    store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    store.retry_interval = 0.05
    released: list[Any] = []
    writer = StoreWriter(store, released.extend)
    refusing = True
    real_append = store._append

    def append(*args: Any) -> None:
        if refusing:
            raise OSError(28, "No space left on device")
        real_append(*args)

    monkeypatch.setattr(store, "_append", append)
    try:
        store.put(a_record(1))
        writer.request()
        wait_for(lambda: store.failing, "the failed flush")
        assert not writer.hold(["state"])  # sent at once, as before a writer thread
        refusing = False
        # Retried without being asked again, once the retry interval has passed.
        wait_for(lambda: store.pending == 0, "the retry to land")
        assert ("event", "ev1") in read_records(store.root)
    finally:
        writer.close()


def test_a_record_put_during_a_flush_stays_queued_for_the_next(
    store: Store, monkeypatch: pytest.MonkeyPatch
) -> None:
    real_append = store._append

    def append(path: Path, data: bytes, written: Any = None) -> None:
        real_append(path, data, written)
        # Another thread puts while this batch is being synced: a newer ev1, and ev2.
        store.put(Record("event", "ev1", b"newer"))
        store.put(a_record(2))

    monkeypatch.setattr(store, "_append", append)
    store.put(a_record(1))
    assert store.flush()
    assert store.pending == 2
    monkeypatch.setattr(store, "_append", real_append)
    assert store.flush() and store.pending == 0
    records = read_records(store.root)
    assert records[("event", "ev1")].wire == b"newer"
    assert ("event", "ev2") in records
