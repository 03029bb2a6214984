"""The daemon's event path between ticks, on a real Zenoh session (loopback), in-process.

One `Daemon` is driven by hand: the test calls its `tick` and `_wait_until` (the loop's
two halves) itself, so it can tell what happened between two ticks without timing
anything. An operator's Zenoh session in the test puts events as `swarmctl event` does.
"""

from __future__ import annotations

import json
import math
import os
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import zenoh
from fleet_support import base_config

from protocol import codec, keys
from protocol.models import AgentState, Event
from swarmd.config import parse_config
from swarmd.daemon import Daemon
from swarmd.inputs import Received
from swarmd.loop_schedule import RECOMPOSE_SPACING
from swarmd.store import read_records
from tools.sim.fleet import free_ports

pytestmark = pytest.mark.slow
SWARM = "tev"
AGENT = "a1"


def operator_session(port: int) -> zenoh.Session:
    config = {
        "mode": "peer",
        "listen": {"endpoints": ["tcp/127.0.0.1:0"]},
        "connect": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "scouting": {"multicast": {"enabled": False}},
        "transport": {"link": {"tx": {"lease": 1000, "keep_alive": 4}}},
    }
    return zenoh.open(zenoh.Config.from_json5(json.dumps(config)))


@pytest.fixture
def daemon(tmp_path: Path) -> Iterator[tuple[Daemon, zenoh.Session]]:
    (port,) = free_ports(1)
    config = parse_config(base_config(SWARM, AGENT, tmp_path / "data", port, []), environ={})
    robot = Daemon(config)
    robot.connect()
    assert robot.bus is not None
    operator = operator_session(port)
    try:
        yield robot, operator
    finally:
        robot.bus.undeclare()
        operator.close()
        assert robot.session is not None
        robot.session.close()
        robot.recorder.close()
        if robot.ingress is not None:
            robot.ingress.close()


def an_event(n: int, origin: str = "op1") -> Event:
    return Event(
        id=f"ev{n}",
        kind="ee" if n % 2 else "dd",
        status="active",
        position=(0.1 + 0.8 * (n % 97) / 97, 0.1 + 0.8 * (n % 89) / 89),
        origin=origin,
        time=time.time(),
        revision=0,
    )


def between_ticks_until(robot: Daemon, condition: Callable[[], bool], what: str) -> None:
    """Run only the loop's between-ticks half (`_wait_until`, in 0.1 s slices) until
    `condition` holds; no tick runs meanwhile. Generous deadline for a busy machine."""
    ticks = robot.timer.ticks
    deadline = time.monotonic() + 30.0
    while not condition():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        robot._wait_until(time.monotonic() + 0.1)
    assert robot.timer.ticks == ticks


def synced(robot: Daemon) -> None:
    """Wait for the writer thread's sync of what the loop queued (a generous deadline)."""
    assert robot.writer.wait_idle(30.0), "the writer thread did not sync within 30 s"


def test_an_event_is_stored_and_acted_on_between_ticks(
    daemon: tuple[Daemon, zenoh.Session],
) -> None:
    robot, operator = daemon
    heard: list[AgentState] = []

    def on_state(sample: zenoh.Sample) -> None:
        heard.append(codec.decode(sample.payload.to_bytes(), AgentState))

    subscriber = operator.declare_subscriber(keys.all_sync(SWARM), on_state)
    robot.tick(time.monotonic())  # the state that an event's state is a copy of
    robot.timer.ticks += 1
    before = robot.core.phi_revision
    seq = robot.core.last_state.seq if robot.core.last_state is not None else None
    event = an_event(1)
    payload = codec.encode(event)

    def taken() -> bool:
        if event.id not in {e.id for e in robot.core.events.all()}:
            # Links take a moment to come up: the same bytes again are a duplicate.
            operator.put(keys.event_key(SWARM, event.id), payload)
            return False
        return True

    between_ticks_until(robot, taken, "the daemon to take the event")
    synced(robot)
    # Phi recomposed and the event on disk, with no tick in between.
    assert robot.core.phi_revision == before + 1
    assert ("event", event.id) in read_records(robot.config.data_dir)
    assert robot.store.pending == 0
    # Peers and operators hear the new phi in a state published between ticks: the last
    # tick's state (its seq) with the new phi and books.
    between_ticks_until(
        robot,
        lambda: any(s.phi_revision == before + 1 for s in heard),
        "a state with the new phi",
    )
    first = next(s for s in heard if s.phi_revision == before + 1)
    assert first.seq == seq and first.events_known == 1
    subscriber.undeclare()


@pytest.mark.parametrize("where", ["between ticks", "at a tick"])
def test_the_state_reporting_an_event_leaves_only_once_the_event_is_durable(
    daemon: tuple[Daemon, zenoh.Session], monkeypatch: pytest.MonkeyPatch, where: str
) -> None:
    robot, operator = daemon
    bus = robot.bus
    assert bus is not None
    robot.tick(time.monotonic())
    robot.timer.ticks += 1
    synced(robot)
    before = robot.core.phi_revision
    # A state whose books changed always goes out on the sync route (`swarmd.fanout`).
    state_key = bus.fanout.sync_key
    publisher = bus.fanout.sync_pub
    sent: list[int] = []  # phi revisions of the states handed to Zenoh, in order

    class Recording:
        def put(self, payload: bytes) -> None:
            sent.append(codec.decode(payload, AgentState).phi_revision)
            publisher.put(payload)

    bus.fanout.sync_pub = Recording()  # type: ignore[assignment]
    at_fsync: list[tuple[bool, int]] = []
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        # While the disk syncs the event (on the writer's thread), no state with the new
        # phi has been handed to Zenoh or queued to be.
        queued = [
            codec.decode(payload, AgentState).phi_revision
            for key, payload, _ in list(bus.outbox._queue)
            if key == state_key
        ]
        out = any(phi > before for phi in [*sent, *queued])
        at_fsync.append((out, robot.core.phi_revision))
        real_fsync(fd)

    monkeypatch.setattr("swarmd.store.os.fsync", fsync)
    event = an_event(7)
    payload = codec.encode(event)

    def taken() -> bool:
        if event.id in {e.id for e in robot.core.events.all()}:
            return True
        operator.put(keys.event_key(SWARM, event.id), payload)
        if where == "at a tick":
            time.sleep(0.05)  # let it land in the inbox, then take it in a tick's drain
            robot.tick(time.monotonic())
            robot.timer.ticks += 1
        else:
            robot._wait_until(time.monotonic() + 0.1)
        return False

    deadline = time.monotonic() + 30.0
    while not taken():
        assert time.monotonic() < deadline, "timed out waiting for the daemon to take it"
    synced(robot)
    assert robot.core.phi_revision == before + 1 and robot.store.pending == 0
    syncs = [out for out, phi in at_fsync if phi == before + 1]
    assert syncs, "the event was never synced"
    assert not syncs[0], "a state with the new phi left before the event's fsync"
    # And it does leave once the event is durable, without another tick.
    deadline = time.monotonic() + 30.0
    while before + 1 not in sent:
        assert time.monotonic() < deadline, f"no state with the new phi sent: {sent}"
        time.sleep(0.01)


def test_a_flood_between_ticks_recomposes_phi_a_bounded_number_of_times_and_commits_in_groups(
    daemon: tuple[Daemon, zenoh.Session],
) -> None:
    robot, operator = daemon
    bus = robot.bus
    assert bus is not None
    takes = 0
    take_urgent = robot.take_urgent

    def counting(bus: Any, deadline: float) -> None:
        nonlocal takes
        takes += 1
        take_urgent(bus, deadline)

    robot.take_urgent = counting  # type: ignore[method-assign]
    robot.tick(time.monotonic())
    # Ten origins: each within its rate limit's burst (200), so every event is admitted.
    events = [an_event(n, origin=f"op{n % 10}") for n in range(600)]
    probe = an_event(10_000)

    def linked() -> bool:
        if probe.id not in {e.id for e in robot.core.events.all()}:
            operator.put(keys.event_key(SWARM, probe.id), codec.encode(probe))
            return False
        return True

    between_ticks_until(robot, linked, "the operator's link")
    for event in events:
        operator.put(keys.event_key(SWARM, event.id), codec.encode(event))
    fsyncs, flushes = robot.store.fsyncs, 0
    recomposes_per_slice = 1 + math.ceil(0.1 / (RECOMPOSE_SPACING * robot.timer.period))
    wanted = {e.id for e in events} | {probe.id}
    deadline = time.monotonic() + 60.0
    while {e.id for e in robot.core.events.all()} != wanted:
        assert time.monotonic() < deadline, f"{len(robot.core.events)} of {len(wanted)} taken"
        # 0.1 s between ticks: at most one recompose per `RECOMPOSE_SPACING` of a tick.
        revision = robot.core.phi_revision
        takes_before = takes
        robot._wait_until(time.monotonic() + 0.1)
        assert robot.core.phi_revision - revision <= recomposes_per_slice
        flushes += takes - takes_before
        robot.tick(time.monotonic())
        robot.timer.ticks += 1
        flushes += 1
    # Everything on disk, in group commits: at most two fsyncs per batch (a take between
    # ticks or a tick; two when the writer thread started a sync in the middle of the
    # batch), far fewer than one per event.
    robot._wait_until(time.monotonic() + 0.1)
    robot.tick(time.monotonic())
    synced(robot)
    flushes += 1 + takes
    stored = {key for kind, key in read_records(robot.config.data_dir) if kind == "event"}
    assert stored == wanted
    assert robot.store.fsyncs - fsyncs <= 2 * flushes
    assert robot.store.fsyncs - fsyncs < len(events) / 4
    assert robot.rejected_total == 0


def test_a_query_is_answered_only_once_what_it_names_is_on_disk(
    daemon: tuple[Daemon, zenoh.Session],
) -> None:
    # An event admitted in a tick's drain waits for the tick's one fsync; a peer's
    # anti-entropy query answered in the same drain lists it. The answer must not leave
    # before the record is durable.
    robot, _ = daemon
    now = time.monotonic()
    event = an_event(1)
    robot.feed(Received(keys.event_key(SWARM, event.id), codec.encode(event), now, "put"))
    assert robot.store.pending == 1  # admitted, not yet synced

    replies: list[tuple[str, int]] = []

    class Query:
        def reply(self, key: str, payload: bytes) -> None:
            replies.append((key, robot.store.pending))

    robot.feed(Received(keys.events_query(SWARM), b"", now, "query"), Query())  # type: ignore[arg-type]
    assert replies == [(keys.event_key(SWARM, event.id), 0)]


def test_a_fetchs_answers_are_taken_between_ticks(daemon: tuple[Daemon, zenoh.Session]) -> None:
    # A robot that rejoins (a thaw, a healed split) catches up without waiting for a tick.
    robot, operator = daemon
    bus = robot.bus
    assert bus is not None
    robot.tick(time.monotonic())
    robot.timer.ticks += 1
    event = an_event(3)

    def answer(query: zenoh.Query) -> None:
        query.reply(keys.event_key(SWARM, event.id), codec.encode(event))

    queryable = operator.declare_queryable(keys.events_query(SWARM), answer)
    asked = 0.0

    def caught_up() -> bool:
        nonlocal asked
        if event.id in {e.id for e in robot.core.events.all()}:
            return True
        if time.monotonic() - asked > 1.0:  # links take a moment to come up: ask again
            bus.ask_peers()
            asked = time.monotonic()
        return False

    between_ticks_until(robot, caught_up, "the fetched event")
    synced(robot)
    assert ("event", event.id) in read_records(robot.config.data_dir)
    queryable.undeclare()


@pytest.mark.parametrize("where", ["between ticks", "at a tick"])
def test_a_slow_disk_is_synced_on_the_writer_not_the_loop(
    daemon: tuple[Daemon, zenoh.Session], monkeypatch: pytest.MonkeyPatch, where: str
) -> None:
    robot, operator = daemon
    robot.tick(time.monotonic())
    robot.timer.ticks += 1
    synced(robot)
    # The disk's last sync took longer than a whole tick interval.
    robot.store.last_sync_s = 10 * robot.timer.period
    syncing_threads: list[str] = []
    real_append = robot.store._append

    def append(*args: Any) -> None:
        syncing_threads.append(threading.current_thread().name)
        real_append(*args)
        robot.store.last_sync_s = 10 * robot.timer.period  # still slow

    monkeypatch.setattr(robot.store, "_append", append)
    event = an_event(5)

    def taken() -> bool:
        if event.id in {e.id for e in robot.core.events.all()}:
            return True
        operator.put(keys.event_key(SWARM, event.id), codec.encode(event))
        if where == "at a tick":
            time.sleep(0.05)  # let it land in the inbox, then take it in a tick's drain
            robot.tick(time.monotonic())
            robot.timer.ticks += 1
        else:
            robot._wait_until(time.monotonic() + 0.1)
        return False

    deadline = time.monotonic() + 30.0
    while not taken():
        assert time.monotonic() < deadline, "timed out waiting for the daemon to take it"
    synced(robot)
    assert ("event", event.id) in read_records(robot.config.data_dir)
    assert syncing_threads and threading.main_thread().name not in syncing_threads
