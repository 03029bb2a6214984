"""The three Zenoh set-ups are config switches: static mesh (test_daemon), multicast scouting,
and a router; plus the systemd notify/watchdog protocol of a real daemon."""

from __future__ import annotations

import contextlib
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from fleet_support import Fleet, Observer

from tools.sim.fleet import free_ports

pytestmark = pytest.mark.slow


def test_multicast_scouting_on_loopback(tmp_path: Path) -> None:
    # No connect lists at all: the daemons find each other by UDP multicast (on `lo`, the only
    # interface multicast scouting works on here) and link directly.
    ports = free_ports(3)
    group_port = free_ports(1)[0]
    fleet = Fleet(tmp_path, "mc", [])
    for name, port in zip(("m1", "m2", "m3"), ports, strict=True):
        fleet.add(
            name,
            port=port,
            zenoh={
                "listen": [f"tcp/127.0.0.1:{port}"],
                "connect": [],
                "multicast": True,
                "multicast_interface": "lo",
                "multicast_address": f"224.0.0.224:{group_port}",
            },
        )
    fleet.start()
    observer = Observer("mc", [f"tcp/127.0.0.1:{p}" for p in ports])
    try:
        # A deadline, not an expectation: three daemons starting at load 29 on 2 cores took
        # most of the 30 s this used to allow before their first state; a starved daemon's
        # newest state may be seconds old, and what counts is the peers it names.
        observer.wait_for(
            lambda s: len(s) == 3 and all(len(x.peers) == 2 for x in s.values()),
            120.0,
            "three daemons to discover each other by multicast",
            fleet,
            max_age=5.0,
        )
    finally:
        observer.close()
        fleet.stop_all()


def test_clients_through_a_router(tmp_path: Path) -> None:
    # The LTE set-up: robots in client mode dial one router and never each other.
    router_port = free_ports(1)[0]
    router = subprocess.Popen(
        [sys.executable, "-m", "tools.cli", "router", "--listen", f"tcp/127.0.0.1:{router_port}"],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    fleet = Fleet(tmp_path, "lte", [])
    try:
        for name in ("c1", "c2"):
            fleet.add(
                name,
                zenoh={"mode": "client", "listen": [], "connect": [f"tcp/127.0.0.1:{router_port}"]},
            )
        fleet.start()
        observer = Observer("lte", [f"tcp/127.0.0.1:{router_port}"])
        try:
            observer.wait_for(
                lambda s: len(s) == 2 and all(len(x.peers) == 1 for x in s.values()),
                30.0,
                "two client-mode daemons to count each other through the router",
                fleet,
            )
        finally:
            observer.close()
    finally:
        fleet.stop_all()
        router.send_signal(signal.SIGINT)
        try:
            router.wait(10)
        except subprocess.TimeoutExpired:
            router.kill()


def test_ready_and_watchdog_pings_stop_when_the_loop_stalls(tmp_path: Path) -> None:
    notify_path = tmp_path / "notify.sock"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(str(notify_path))
    sock.settimeout(0.2)
    fleet = Fleet(tmp_path, "sd", ["n1"])
    daemon = fleet.daemons["n1"]
    # WatchdogSec=1: the daemon pings at least every 0.5 s from its control loop.
    daemon.start(extra_env={"NOTIFY_SOCKET": str(notify_path), "WATCHDOG_USEC": "1000000"})
    assert daemon.process is not None
    messages: list[tuple[float, str]] = []

    def listen(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                data = sock.recv(4096).decode()
            except TimeoutError:
                continue
            messages.append((time.monotonic(), data))

    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline and (
            not any("READY=1" in m for _, m in messages)
            or sum("WATCHDOG=1" in m for _, m in messages) < 10
        ):
            listen(0.5)
        assert any("READY=1" in m for _, m in messages), fleet.logs()
        pings = [t for t, m in messages if "WATCHDOG=1" in m]
        assert len(pings) >= 10
        # Freeze the process as a stalled loop would: the pings stop. What it sent before
        # the stop is drained first (a busy listener may not have read it yet).
        daemon.process.send_signal(signal.SIGSTOP)
        time.sleep(0.3)
        sock.setblocking(False)
        with contextlib.suppress(BlockingIOError):
            while True:
                sock.recv(4096)
        sock.settimeout(0.2)
        messages.clear()
        listen(2.0)
        assert not [m for _, m in messages if "WATCHDOG=1" in m]
        daemon.process.send_signal(signal.SIGCONT)
        messages.clear()
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not any("WATCHDOG=1" in m for _, m in messages):
            listen(0.5)
        assert any("WATCHDOG=1" in m for _, m in messages)
    finally:
        if daemon.process is not None:
            daemon.process.send_signal(signal.SIGCONT)
        assert daemon.terminate() == 0
        sock.close()


def test_listen_port_in_use_at_boot_is_retried(tmp_path: Path) -> None:
    """A robot that boots before its network (here: its port held by another program) keeps
    covering alone and joins once Zenoh can open; it does not exit with the config code."""
    fleet = Fleet(tmp_path, "boot", ["b1", "b2"])
    squatter = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    squatter.bind(("127.0.0.1", fleet.ports["b1"]))
    squatter.listen()
    observer = Observer("boot", [f"tcp/127.0.0.1:{fleet.ports['b2']}"])
    try:
        fleet.start()
        daemon = fleet.daemons["b1"]
        deadline = time.monotonic() + 60.0
        while "cannot open Zenoh" not in daemon.log_text() and time.monotonic() < deadline:
            assert daemon.running, daemon.log_text()
            time.sleep(0.2)
        assert "covering alone, retrying every" in daemon.log_text(), daemon.log_text()
        observer.wait_for(lambda s: "b2" in s, 30.0, "b2 to run", fleet)
        time.sleep(2.0)
        assert daemon.running, daemon.log_text()
        assert "b1" not in observer.fresh()
        squatter.close()
        # It ticked all along: its first state heard already counts the ticks while offline.
        observer.wait_for(
            lambda s: "b1" in s and "b2" in s["b1"].peers and "b1" in s["b2"].peers,
            60.0,
            "b1 to join once its port is free",
            fleet,
        )
        assert observer.fresh()["b1"].loop.ticks > 10
        assert daemon.log_text().count("cannot open Zenoh") == 1, "logged once"
    finally:
        squatter.close()
        observer.close()
        fleet.stop_all()
