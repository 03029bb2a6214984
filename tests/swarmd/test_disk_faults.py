"""The data directory on a full or read-only disk: a small tmpfs the test mounts (as root).

At start the daemon must refuse with one line and exit 78; at runtime a failed write is
logged and the daemon keeps running and obeying events, keeps the record pending and writes
it once the disk takes writes again (without any new event arriving); the next start finds
an intact store holding every event either way. Without root (or mount) the tests skip,
except under CI=true.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from builders import dd_event
from fleet_support import Fleet, Observer

from protocol import codec, keys
from protocol.models import Event
from swarmd.store import Store

pytestmark = pytest.mark.slow
SWARM = "df"
AGENT = "disk"
LATE = [f"dd-late-{i}" for i in range(40)]


def _unavailable(reason: str) -> None:
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI must run the disk-fault tests: {reason}")
    pytest.skip(reason)


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterator[Path]:
    """A 1 MiB tmpfs, unmounted afterwards whatever happens."""
    if os.geteuid() != 0:
        _unavailable("mounting a tmpfs needs root")
    # The daemon's data directory itself (Fleet puts it at <root>/<agent>-data).
    mount_point = tmp_path / f"{AGENT}-data"
    mount_point.mkdir()
    result = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=1m,mode=0755", "swarmd-test", str(mount_point)],
        capture_output=True,
        text=True,
    )
    if result.returncode != 0:
        _unavailable(f"cannot mount a tmpfs: {result.stderr.strip()}")
    try:
        yield mount_point
    finally:
        # A read-only bind mount may sit on top of the tmpfs; take both off.
        for _ in range(2):
            subprocess.run(["umount", "-l", str(mount_point)], capture_output=True)


def read_only(mount_point: Path) -> None:
    """Make the directory read-only under a running daemon.

    A read-only bind mount on top: remounting the tmpfs itself is refused (EBUSY) while a
    file on it is open for writing, and the daemon may hold one (its recording).
    """
    subprocess.run(["mount", "--bind", str(mount_point), str(mount_point)], check=True)
    subprocess.run(["mount", "-o", "remount,bind,ro", str(mount_point)], check=True)


def writable(mount_point: Path) -> None:
    subprocess.run(["umount", str(mount_point)], check=True)


def fill(mount_point: Path) -> Path:
    """Fill the disk to the last byte; returns the filler to delete."""
    filler = mount_point / "filler"
    fd = os.open(filler, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    try:
        for size in (65536, 1):
            with contextlib.suppress(OSError):
                while True:
                    os.write(fd, b"\0" * size)
    finally:
        with contextlib.suppress(OSError):
            os.close(fd)
    return filler


def run_once(config: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "swarmd.cli", "run", "--config", str(config)],
        capture_output=True,
        text=True,
        timeout=60,
    )


def fleet_on(mount_point: Path, root: Path) -> Fleet:
    assert mount_point == root / f"{AGENT}-data"
    return Fleet(root, SWARM, [AGENT])


def event(event_id: str, x: float) -> Event:
    return dd_event(event_id, x, at=time.time())


def check_store(data: Path, expect_events: set[str]) -> None:
    loaded = Store(data).load()
    assert {e.id for e in loaded.events} == expect_events
    assert not loaded.quarantined, loaded.quarantined
    assert not list(data.rglob("*.tmp")), "a torn temporary file was left behind"
    assert not (data / "quarantine").exists()


def test_full_disk_at_start_refuses_with_one_line(small_disk: Path, tmp_path: Path) -> None:
    fleet = fleet_on(small_disk, tmp_path)
    fill(small_disk)
    result = run_once(fleet.daemons[AGENT].config)
    assert result.returncode == 78, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "No space left on device" in lines[0], result.stderr
    assert "Traceback" not in result.stderr


def test_read_only_disk_at_start_refuses_with_one_line(small_disk: Path, tmp_path: Path) -> None:
    fleet = fleet_on(small_disk, tmp_path)
    read_only(small_disk)
    result = run_once(fleet.daemons[AGENT].config)
    assert result.returncode == 78, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Read-only file system" in lines[0], result.stderr


@pytest.mark.parametrize("fault", ["full", "read-only"])
def test_runtime_disk_fault_is_logged_and_obeyed(
    small_disk: Path, tmp_path: Path, fault: str
) -> None:
    fleet = fleet_on(small_disk, tmp_path)
    daemon = fleet.daemons[AGENT]
    data = small_disk
    fleet.start()
    observer = Observer(SWARM, fleet.endpoints)
    try:
        observer.wait_for(lambda s: AGENT in s, 30.0, "the daemon to run", fleet)
        observer.put(keys.event_key(SWARM, "dd-ok"), codec.encode(event("dd-ok", 0.3)))
        observer.wait_for(lambda s: s[AGENT].events_known == 1, 20.0, "the first event", fleet)
        before = observer.fresh()[AGENT]
        filler = fill(small_disk) if fault == "full" else None
        if fault == "read-only":
            read_only(small_disk)
        # More than the journal's last, partly used page holds: the disk must refuse some.
        for i, name in enumerate(LATE):
            observer.put(keys.event_key(SWARM, name), codec.encode(event(name, 0.1 + i / 60)))
        # Obeyed although it cannot be stored: a DD must be avoided even on a broken disk.
        observer.wait_for(
            lambda s: (
                s[AGENT].events_known == 1 + len(LATE)
                and s[AGENT].phi_revision > before.phi_revision
            ),
            20.0,
            "the daemon to obey the event it cannot store",
            fleet,
        )
        observer.wait_for(
            lambda s: s[AGENT].loop.ticks > before.loop.ticks + 5,
            20.0,
            "the daemon to keep ticking",
            fleet,
        )
        assert daemon.running, daemon.log_text()
        reason = "No space left on device" if fault == "full" else "Read-only file system"
        assert f"cannot write {data / 'journal'}" in daemon.log_text(), daemon.log_text()
        assert reason in daemon.log_text()
        if filler is not None:
            filler.unlink()
        else:
            writable(small_disk)
        # The event that arrived while the disk refused is written once it takes writes,
        # though no new event arrives to prompt it.
        deadline = time.monotonic() + 15.0
        while "writes land again" not in daemon.log_text():
            assert time.monotonic() < deadline, daemon.log_text()
            time.sleep(0.2)
        assert daemon.terminate() == 0, daemon.log_text()
    finally:
        observer.close()
        fleet.stop_all()
    # The next start finds an intact store holding both events.
    check_store(data, {"dd-ok", *LATE})
    daemon.start()
    observer = Observer(SWARM, fleet.endpoints)
    try:
        observer.wait_for(
            lambda s: AGENT in s and s[AGENT].events_known == 1 + len(LATE),
            30.0,
            "the daemon to restart on its store",
            fleet,
        )
        assert f"restored {1 + len(LATE)} events" in daemon.log_text()
        assert "quarantined" not in daemon.log_text()
    finally:
        observer.close()
        fleet.stop_all()
