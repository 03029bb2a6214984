"""swarmd.notify against a real AF_UNIX datagram socket standing in for systemd."""

from __future__ import annotations

import itertools
import os
import socket
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from swarmd.notify import Notifier


class FakeManager:
    """The receiving end of NOTIFY_SOCKET: a thread stamps each datagram as it arrives."""

    def __init__(self, address: str | bytes) -> None:
        self.sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.bind(address)
        self.sock.settimeout(0.05)
        self.messages: list[tuple[float, dict[str, str]]] = []
        self._seen = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            except OSError:
                return
            fields = dict(line.split("=", 1) for line in data.decode().split("\n"))
            with self._lock:
                self.messages.append((time.monotonic(), fields))

    def snapshot(self) -> list[tuple[float, dict[str, str]]]:
        with self._lock:
            return list(self.messages)

    def wait_for(self, key: str, timeout: float = 2.0) -> dict[str, str]:
        """The next not yet returned message carrying `key`."""
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            with self._lock:
                for i in range(self._seen, len(self.messages)):
                    if key in self.messages[i][1]:
                        self._seen = i + 1
                        return self.messages[i][1]
            time.sleep(0.005)
        raise AssertionError(f"{key} never arrived; got {self.snapshot()!r}")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.sock.close()


@pytest.fixture
def manager(tmp_path: Path) -> Iterator[tuple[FakeManager, str]]:
    path = str(tmp_path / "notify.sock")
    mgr = FakeManager(path)
    try:
        yield mgr, path
    finally:
        mgr.close()


def test_unset_socket_is_a_noop() -> None:
    n = Notifier.from_env({})
    assert not n.enabled
    assert n.ready("x") is False
    assert n.watchdog() is False
    assert n.status("x") is False
    assert n.stopping() is False
    assert (n.sent, n.errors) == (0, 0)


def test_ready_status_stopping_arrive(manager: tuple[FakeManager, str]) -> None:
    mgr, path = manager
    with Notifier.from_env({"NOTIFY_SOCKET": path}) as n:
        assert n.enabled and not n.watchdog_enabled
        assert n.ready("running\nwith 3 peers")
        fields = mgr.wait_for("READY")
        assert fields == {"READY": "1", "STATUS": "running with 3 peers"}
        assert n.status("3 peers")
        assert mgr.wait_for("STATUS")["STATUS"] == "3 peers"
        assert n.stopping("bye")
        assert mgr.wait_for("STOPPING") == {"STOPPING": "1", "STATUS": "bye"}
        assert (n.sent, n.errors) == (3, 0)


def test_abstract_socket(tmp_path: Path) -> None:
    name = f"swarmd-test-{os.getpid()}-{time.monotonic_ns()}"
    mgr = FakeManager(b"\0" + name.encode())
    try:
        n = Notifier.from_env({"NOTIFY_SOCKET": "@" + name})
        assert n.ready()
        assert mgr.wait_for("READY") == {"READY": "1"}
        n.close()
    finally:
        mgr.close()


def test_socket_errors_are_counted_not_raised(tmp_path: Path) -> None:
    n = Notifier.from_env(
        {"NOTIFY_SOCKET": str(tmp_path / "missing.sock"), "WATCHDOG_USEC": "1000000"}
    )
    assert n.ready("x") is False
    assert n.status("y") is False
    assert n.errors == 2 and n.sent == 0
    assert n.last_error is not None


def test_unsupported_address_is_disabled() -> None:
    assert not Notifier.from_env({"NOTIFY_SOCKET": "vsock:2:1234"}).enabled
    assert not Notifier.from_env({"NOTIFY_SOCKET": "relative.sock"}).enabled


def test_watchdog_pid_of_another_process_disables_watchdog(
    manager: tuple[FakeManager, str],
) -> None:
    _, path = manager
    env = {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000"}
    assert Notifier.from_env({**env, "WATCHDOG_PID": str(os.getpid())}).watchdog_enabled
    other = Notifier.from_env({**env, "WATCHDOG_PID": str(os.getpid() + 1)})
    assert other.enabled and not other.watchdog_enabled
    assert other.watchdog() is False
    assert not Notifier.from_env({**env, "WATCHDOG_USEC": "garbage"}).watchdog_enabled


def test_watchdog_rate_limit_with_fake_clock(manager: tuple[FakeManager, str]) -> None:
    _, path = manager
    now = [100.0]
    n = Notifier.from_env({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"}, clock=lambda: now[0])
    assert n.watchdog_interval == 2.0
    sent = []
    for _ in range(80):  # 10 s of an 8 Hz loop; binary-exact steps keep the count exact
        sent.append(n.watchdog())
        now[0] += 0.125
    # One ping per half interval (1 s): the first tick, then every 8th.
    assert [i for i, s in enumerate(sent) if s] == list(range(0, 80, 8))


def test_ready_counts_as_a_ping(manager: tuple[FakeManager, str]) -> None:
    mgr, path = manager
    now = [0.0]
    n = Notifier.from_env({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "1000000"}, clock=lambda: now[0])
    n.ready()
    assert mgr.wait_for("READY") == {"READY": "1", "WATCHDOG": "1"}
    now[0] = 0.2
    assert n.watchdog() is False
    now[0] = 0.5
    assert n.watchdog() is True


def test_watchdog_follows_the_loop_and_stops_when_it_stalls(
    manager: tuple[FakeManager, str],
) -> None:
    # Judged on the send times the notifier itself took (its clock), and on the datagrams
    # that arrived, counted rather than timed: the receiving thread stamps late on a loaded
    # machine, which once put a ping sent before the stall inside it.
    mgr, path = manager
    interval = 0.2  # WATCHDOG_USEC=200000: a ping is due every 0.1 s
    readings: list[float] = []

    def clock() -> float:
        readings.append(time.monotonic())
        return readings[-1]

    n = Notifier.from_env(
        {"NOTIFY_SOCKET": path, "WATCHDOG_USEC": str(int(interval * 1e6))}, clock=clock
    )
    n.ready()
    mgr.wait_for("READY", timeout=30.0)
    sent: list[float] = []

    def run_loop(seconds: float, least_pings: int, hz: float = 100.0) -> list[float]:
        """Tick for `seconds` and until `least_pings` were sent (a starved thread ticks
        rarely), at most 60 s; the send times."""
        start = time.monotonic()
        pings: list[float] = []
        while time.monotonic() - start < seconds or len(pings) < least_pings:
            assert time.monotonic() - start < 60.0, f"only {len(pings)} pings in 60 s"
            if n.watchdog():
                pings.append(readings[-1])
            time.sleep(1.0 / hz)
        sent.extend(pings)
        return pings

    running = run_loop(1.0, least_pings=3)
    time.sleep(0.6)  # the loop is stuck: nobody calls watchdog(), and nothing pings
    resumed = run_loop(0.3, least_pings=1)
    # At most one ping per interval / 2 however busy the machine is (the rate limit, on the
    # notifier's own clock: exact); scheduler jitter only delays pings, so no lower bound.
    gaps = [b - a for a, b in itertools.pairwise(running)]
    assert min(gaps) >= interval / 2, gaps
    elapsed = running[-1] - running[0]
    assert len(running) <= elapsed / (interval / 2) + 1, running
    print(f"watchdog pings: {len(running)} in {elapsed:.2f} s, largest gap {max(gaps):.3f} s")
    # The first tick after the stall pings at once (more than interval / 2 went by).
    assert resumed[0] - running[-1] >= 0.6, (running[-1], resumed)
    # Every ping sent arrived, and nothing else did: none came while the loop was stuck.
    deadline = time.monotonic() + 30.0

    def pings_received() -> int:
        frames = mgr.snapshot()
        return sum(1 for _, f in frames if f.get("WATCHDOG") == "1" and "READY" not in f)

    while pings_received() < len(sent) and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(0.2)  # and a stray one would have arrived by now
    assert pings_received() == len(sent)
    assert n.errors == 0
