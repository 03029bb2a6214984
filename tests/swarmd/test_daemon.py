"""Real daemons, real Zenoh on loopback: the swarm behaviours of issue #3.

Four `swarmd` processes form a static mesh on 127.0.0.1. The test process joins as an
observer (its own Zenoh session) and as an operator (`swarmctl` in-process).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import msgpack
import pytest
from fleet_support import Fleet, Observer, connect_args, observed, run_swarmctl

from protocol import codec, keys
from protocol.models import CkUpdate, Event
from protocol.signed import unwrap
from swarmd.store import read_records

pytestmark = pytest.mark.slow
SWARM = "t3"
AGENTS = ["a1", "a2", "a3", "a4"]


@pytest.fixture(scope="module")
def swarm(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Fleet, Observer]]:
    fleet = Fleet(tmp_path_factory.mktemp("fleet"), SWARM, AGENTS)
    with observed(fleet) as observer:
        yield fleet, observer


def test_ck_exchange_among_four(swarm: tuple[Fleet, Observer]) -> None:
    _, observer = swarm
    states = observer.fresh()
    for agent, state in states.items():
        assert sorted(state.peers) == sorted(a for a in AGENTS if a != agent)
        assert state.loop.ticks > 0
        assert state.metric > 0


def test_event_from_cli_reaches_every_daemon(
    swarm: tuple[Fleet, Observer], capsys: pytest.CaptureFixture[str]
) -> None:
    fleet, observer = swarm
    before = {a: s.phi_revision for a, s in observer.fresh().items()}
    code, out, err = run_swarmctl(
        ["event", "dd", "--at", "0.4,0.6", "--id", "dd-cli", *connect_args(fleet)], capsys
    )
    assert code == 0, err
    assert "dd-cli" in out
    observer.wait_for(
        lambda s: all(s[a].events_known >= 1 and s[a].phi_revision > before[a] for a in AGENTS),
        20.0,
        "every daemon to know the event and recompose phi",
        fleet,
    )
    for agent in AGENTS:
        # Stored in the tick's group commit, a moment after phi: wait for it, generously.
        deadline = time.monotonic() + 5.0
        records = read_records(fleet.root / f"{agent}-data")
        while ("event", "dd-cli") not in records and time.monotonic() < deadline:
            time.sleep(0.05)
            records = read_records(fleet.root / f"{agent}-data")
        stored = records[("event", "dd-cli")]
        assert codec.decode(unwrap(stored.wire), Event).kind == "dd"


def test_cli_mistakes_are_one_line(
    swarm: tuple[Fleet, Observer], capsys: pytest.CaptureFixture[str]
) -> None:
    fleet, _ = swarm
    code, _, err = run_swarmctl(["event", "ee", "--at", "1.5,0.2", *connect_args(fleet)], capsys)
    assert code == 2 and "outside the workspace" in err and len(err.strip().splitlines()) == 1
    code, _, err = run_swarmctl(["event", "clear", "no-such-event", *connect_args(fleet)], capsys)
    assert code == 2 and "unknown event id 'no-such-event'" in err
    assert "Traceback" not in err
    code, _, err = run_swarmctl(
        ["event", "ee", "--at", "0.2,0.2", "--swarm", "nobody", "--connect", "tcp/127.0.0.1:9"],
        capsys,
    )
    assert code == 2 and "no swarm 'nobody' reachable" in err


def test_peers_and_watch(swarm: tuple[Fleet, Observer], capsys: pytest.CaptureFixture[str]) -> None:
    fleet, _ = swarm
    code, out, err = run_swarmctl(["peers", *connect_args(fleet)], capsys)
    assert code == 0, err
    lines = out.strip().splitlines()
    assert lines[0].split()[:3] == ["agent", "role", "x"]
    assert {line.split()[0] for line in lines[1:]} >= set(AGENTS)
    code, out, err = run_swarmctl(["watch", "--count", "1", *connect_args(fleet)], capsys)
    assert code == 0, err
    assert "mean ergodic metric" in out and "a1" in out


def test_peers_through_one_endpoint_lists_the_whole_swarm(
    swarm: tuple[Fleet, Observer], capsys: pytest.CaptureFixture[str]
) -> None:
    fleet, _ = swarm
    for endpoint in (*fleet.endpoints, fleet.endpoints[0]):
        code, out, err = run_swarmctl(
            ["peers", "--swarm", SWARM, "--connect", endpoint, "--listen", "2"], capsys
        )
        assert code == 0, err
        listed = {line.split()[0] for line in out.strip().splitlines()[1:]}
        assert listed == set(AGENTS), out
        assert "no state heard" not in out


def test_operator_region_and_late_joiner(
    swarm: tuple[Fleet, Observer], capsys: pytest.CaptureFixture[str]
) -> None:
    fleet, observer = swarm
    code, _, err = run_swarmctl(
        [
            "command",
            "region",
            "--polygon",
            "0.1,0.1 0.4,0.1 0.4,0.4",
            "--operator",
            "tablet",
            *connect_args(fleet),
        ],
        capsys,
    )
    assert code == 0, err
    observer.wait_for(
        lambda s: all(s[a].command_id == "tablet-0" for a in AGENTS),
        20.0,
        "every daemon to take the command",
        fleet,
    )
    late = fleet.add("a5")
    late.start()
    observer.wait_for(
        lambda s: "a5" in s and s["a5"].events_known >= 1 and s["a5"].command_id == "tablet-0",
        20.0,
        "the late joiner to learn the events and the command",
        fleet,
    )
    observer.wait_for(
        lambda s: all(len(s[a].peers) == 4 for a in AGENTS),
        10.0,
        "the others to count the late joiner",
        fleet,
    )
    assert late.terminate() == 0
    observer.wait_for(
        lambda s: all("a5" not in s[a].peers for a in AGENTS),
        20.0,
        "the others to drop a5 after its clean exit",
        fleet,
    )


def test_kill_and_restart(
    swarm: tuple[Fleet, Observer], capsys: pytest.CaptureFixture[str]
) -> None:
    fleet, observer = swarm
    victim = fleet.daemons["a4"]
    if observer.fresh()["a4"].events_known == 0:
        # Run alone (-k), no earlier test gave the swarm an event to restore: give it one.
        code, _, err = run_swarmctl(
            ["event", "ee", "--at", "0.3,0.7", "--id", "ee-kill", *connect_args(fleet)], capsys
        )
        assert code == 0, err
        observer.wait_for(
            lambda s: s["a4"].events_known >= 1, 20.0, "the victim to store an event", fleet
        )
    known = observer.fresh()["a4"].events_known
    victim.kill()
    took = observer.wait_for(
        lambda s: all("a4" not in s[a].peers for a in ("a1", "a2", "a3")),
        20.0,
        "the others to drop the killed daemon",
        fleet,
    )
    print(f"the others dropped the killed daemon after {took:.2f} s")
    # The others keep covering: their loops tick and their metric stays finite.
    ticks = {a: observer.fresh()[a].loop.ticks for a in ("a1", "a2", "a3")}
    observer.wait_for(
        lambda s: all(s[a].loop.ticks >= ticks[a] + 8 for a in ticks),
        20.0,
        "the others to keep ticking",
        fleet,
    )
    victim.start()
    observer.wait_for(
        lambda s: (
            "a4" in s
            and s["a4"].events_known >= 1
            and all("a4" in s[a].peers for a in ("a1", "a2", "a3"))
        ),
        20.0,
        "the restarted daemon to rejoin",
        fleet,
    )
    assert f"restored {known} event" in victim.log_text()


def test_hostile_bytes_on_every_key(swarm: tuple[Fleet, Observer]) -> None:
    _, observer = swarm
    base = {a: s for a, s in observer.fresh().items() if a in AGENTS}
    hostile = [
        b"",
        b"\x00",
        b"\xff" * 300,
        b"\x93\x01\x02",
        os.urandom(2000),
        codec.encode(
            CkUpdate.from_array("a2", 10**9, 0.0, 1.0, __import__("numpy").ones((10, 10)))
        ),
    ]
    keys_to_hit = [
        keys.ck_key(SWARM, "a1"),
        keys.sync_key(SWARM, "a1"),
        keys.event_key(SWARM, "bad"),
        keys.command_key(SWARM, "evil"),
        keys.ck_key(SWARM, "ghost"),
        f"swarm/{SWARM}/agent/x/y/ck",
    ]
    start = time.monotonic()
    sent = 0
    while time.monotonic() - start < 2.0:
        for key in keys_to_hit:
            for payload in hostile:
                observer.put(key, payload)
                sent += 1
    # Every daemon rejects the junk, keeps its books and keeps ticking.
    observer.wait_for(
        lambda s: all(
            s[a].loop.rejected > base[a].loop.rejected and s[a].loop.ticks > base[a].loop.ticks + 5
            for a in AGENTS
        ),
        20.0,
        "every daemon to reject the junk and keep ticking",
    )
    after = observer.fresh()
    for agent in AGENTS:
        assert after[agent].events_known == base[agent].events_known
    overruns = {a: after[a].loop.overruns - base[a].loop.overruns for a in AGENTS}
    print(f"hostile bytes: {sent} sent, overruns during the flood {overruns}")
    assert sent > 100


def test_sigterm_exits_cleanly_and_fast(tmp_path: Path) -> None:
    fleet = Fleet(tmp_path, "t3-exit", ["solo"])
    fleet.start()
    observer = Observer("t3-exit", fleet.endpoints)
    try:
        observer.wait_for(lambda s: "solo" in s, 20.0, "the daemon to run", fleet)
        daemon = fleet.daemons["solo"]
        assert daemon.process is not None
        start = time.monotonic()
        # 0, not SIGKILL's -9: the daemon exited on its own.
        code = daemon.terminate(timeout=30.0)
        assert code == 0, daemon.log_text()
        print(f"SIGTERM to exit: {time.monotonic() - start:.2f} s")
    finally:
        observer.close()
        fleet.stop_all()


def test_bad_config_is_one_line(tmp_path: Path) -> None:
    config = tmp_path / "bad.toml"
    config.write_text('swarm = "s"\nagent = "a"\n[loop]\nrate_hz = -1\n')
    result = subprocess.run(
        [sys.executable, "-m", "swarmd.cli", "run", "--config", str(config)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 78
    assert result.stderr.strip().count("\n") == 0
    assert "loop.rate_hz" in result.stderr


def test_the_ingress_socket_takes_a_robots_own_report_and_survives_garbage(
    swarm: tuple[Fleet, Observer],
) -> None:
    """A process on the robot reports through `<data_dir>/ingress.sock`: garbage and
    absurd values there are refused and counted, the loop ticks on, and a real report is
    relayed to the whole swarm."""
    import socket

    from swarmd.ingress import frame, send

    fleet, observer = swarm
    path = fleet.root / "a1-data" / "ingress.sock"
    before = observer.fresh()["a1"]
    absurd = msgpack.unpackb(
        codec.encode(
            Event(
                id="ingress-absurd",
                kind="dd",
                status="active",
                position=(0.5, 0.5),
                origin="op",
                time=1.0,
                revision=0,
            )
        ),
        raw=False,
    )
    absurd["b"].update(sigma=[1e-300, 1e-300], weight=1e308, time=1e300, revision=2**63)
    with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as sender:
        for datagram in (
            b"",
            b"no separator at all",
            b"\xff\xfe\x00junk",
            frame("not/a/key", b"x"),
            frame(keys.event_key(SWARM, "ingress-absurd"), msgpack.packb(absurd)),
            b"k" * 100_000,  # past the largest datagram the daemon reads
        ):
            sender.sendto(datagram, str(path))
    report = Event(
        id="ingress-ee",
        kind="ee",
        status="active",
        position=(0.6, 0.4),
        origin="a1",
        time=time.time(),
        revision=0,
    )
    send(path, keys.event_key(SWARM, report.id), codec.encode(report))
    observer.wait_for(
        lambda s: all(s[a].events_known > before.events_known for a in AGENTS),
        20.0,
        "every daemon to hold the event reported on a1's socket",
        fleet,
    )
    # Four datagrams that are not <key> NUL <message>, a key that is not ours, an event
    # past every bound: each refused and counted (a state sent the moment the event was
    # taken still carries the last tick's count, so wait for the next).
    observer.wait_for(
        lambda s: s["a1"].loop.rejected >= before.loop.rejected + 6,
        20.0,
        "a1 to count six rejections",
        fleet,
    )
    after = observer.fresh()["a1"]
    assert after.loop.ticks > before.loop.ticks and fleet.daemons["a1"].running
    assert ("event", "ingress-absurd") not in read_records(fleet.root / "a1-data")
    assert "ingress:framing" in fleet.daemons["a1"].log_text()
