"""Where a robot's state goes (`swarmd.fanout`), over real Zenoh sessions on loopback.

Three buses of one swarm and an operator session: `near` stands in the sender's cell,
`far` across the workspace. Every state reaches the neighbour and the watching operator;
the far peer gets the sync states only (about 1 Hz, and at once when the books change).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator

import pytest
import zenoh
from builders import agent_state, loop_stats

from protocol import codec, keys
from protocol.models import AgentState
from swarmd.bus import SwarmBus, close_session
from swarmd.fanout import cell_of, left_cell, neighbourhood
from tools.sim.fleet import free_ports

SWARM = "fo"
TICKS = 30
"""States the sender publishes, one per 0.1 s (3 s: three sync periods)."""


def state(agent: str, seq: int, position: tuple[float, float], digest: str) -> AgentState:
    return agent_state(
        agent,
        seq=seq,
        time=1.0 + seq,
        position=position,
        loop=loop_stats(ticks=seq),
        digest=digest,
    )


def test_cells() -> None:
    assert cell_of((0.0, 0.0)) == (0, 0)
    assert cell_of((0.25, 0.99)) == (2, 9)
    assert cell_of((-0.01, 1.05)) == (0, 10)  # clamped below at 0
    assert len(neighbourhood((0, 0))) == 4 and len(neighbourhood((3, 4))) == 9
    assert not left_cell((0.205, 0.15), (1, 1))  # 5 % past the edge: stays
    assert left_cell((0.215, 0.15), (1, 1))  # 15 % past: moves


def test_near_and_sync_keys_parse_as_states() -> None:
    for key in (keys.sync_key(SWARM, "r1"), keys.near_key(SWARM, "r1", (3, 12))):
        assert keys.parse_key(key, SWARM) == keys.ParsedKey(SWARM, "state", "r1")
    for bad in (
        f"swarm/{SWARM}/agent/r1/near/-1/2",
        f"swarm/{SWARM}/agent/r1/near/1",
        f"swarm/{SWARM}/agent/r1/near/a/2",
        f"swarm/{SWARM}/agent/r1/near/12345/2",
    ):
        with pytest.raises(ValueError):
            keys.parse_key(bad, SWARM)
    with pytest.raises(ValueError):
        keys.near_key(SWARM, "r1", (-1, 0))


def _session(port: int, connect: list[int]) -> zenoh.Session:
    config = {
        "mode": "peer",
        "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "connect": {"endpoints": [f"tcp/127.0.0.1:{p}" for p in connect]},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    return zenoh.open(zenoh.Config.from_json5(json.dumps(config)))


def _wait(condition: Callable[[], bool], timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


@pytest.fixture
def sessions() -> Iterator[list[zenoh.Session]]:
    ports = free_ports(4)
    opened = [_session(port, ports[:index]) for index, port in enumerate(ports)]
    try:
        yield opened
    finally:
        for session in opened:
            close_session(session)


def _drain(bus: SwarmBus) -> list[AgentState]:
    return [codec.decode(i.payload, AgentState) for i in bus.drain(bus.state_sub, 10_000)]


def test_state_routes(sessions: list[zenoh.Session]) -> None:
    sender = SwarmBus(sessions[0], SWARM, "tx")
    near = SwarmBus(sessions[1], SWARM, "near")
    far = SwarmBus(sessions[2], SWARM, "far")
    watched: list[bytes] = []
    operator = sessions[3].declare_subscriber(
        keys.all_state(SWARM), lambda s: watched.append(s.payload.to_bytes())
    )
    buses = [sender, near, far]
    operator_left = False
    try:
        here, there = (0.45, 0.45), (0.95, 0.05)
        now = time.monotonic()
        # The receivers declare their neighbourhoods with their first own state.
        near.publish(keys.state_key(SWARM, "near"), state("near", 0, here, "0" * 16), now)
        far.publish(keys.state_key(SWARM, "far"), state("far", 0, there, "0" * 16), now)
        probe = 0

        def neighbour_hears() -> bool:
            nonlocal probe
            probe += 1
            message = state("tx", 10_000 + probe, here, "0" * 16)
            sender.publish(keys.state_key(SWARM, "tx"), message, time.monotonic())
            time.sleep(0.05)
            return any(s.agent == "tx" for s in _drain(near)) and bool(watched)

        _wait(neighbour_hears, 10.0, "the neighbour and the operator to match")
        time.sleep(1.2)  # the probes' last sync period ends
        for bus in (near, far):
            _drain(bus)
        watched.clear()

        start = time.monotonic()
        for seq in range(TICKS):
            digest = "1" * 16 if seq == 15 else "0" * 16  # books change once, mid-window
            message = state("tx", seq, here, digest)
            sender.publish(keys.state_key(SWARM, "tx"), message, time.monotonic())
            time.sleep(max(0.0, start + 0.1 * (seq + 1) - time.monotonic()))
        time.sleep(0.5)

        near_seqs = {s.seq for s in _drain(near) if s.agent == "tx"}
        far_seqs = sorted(s.seq for s in _drain(far) if s.agent == "tx")
        watch_seqs = {codec.decode(p, AgentState).seq for p in watched}
        # Loopback loses nothing: the neighbour and the operator get every state.
        assert near_seqs >= set(range(TICKS)), sorted(near_seqs)
        assert watch_seqs >= set(range(TICKS)), sorted(watch_seqs)
        # The far peer: one per second of the window (give or take one at each end), plus
        # the two books changes (to "1" and back), never the full rate.
        assert 3 <= len(far_seqs) <= 7, far_seqs
        assert 15 in far_seqs and 16 in far_seqs, far_seqs
        assert sender.fanout.sent["sync"] < TICKS // 3

        # The operator leaves: Zenoh's matching notice stops the watch route (no watcher,
        # no state on agent/<a>/state), without the loop asking Zenoh at every state.
        operator.undeclare()
        operator_left = True

        def unwatched() -> bool:
            message = state("tx", 20_000, here, "0" * 16)
            sender.publish(keys.state_key(SWARM, "tx"), message, time.monotonic())
            return not sender.fanout.watch_match.matching(time.monotonic())

        _wait(unwatched, 10.0, "the watch route to see that nobody watches")
        before = sender.fanout.sent["watch"]
        for seq in range(5):
            message = state("tx", 30_000 + seq, here, "0" * 16)
            sender.publish(keys.state_key(SWARM, "tx"), message, time.monotonic())
        assert sender.fanout.sent["watch"] == before
        assert sender.fanout.sent["near"] >= TICKS  # the neighbour is still heard
    finally:
        if not operator_left:
            operator.undeclare()
        for bus in buses:
            bus.undeclare()


def test_queries_waiting_says_when_a_peer_asked(sessions: list[zenoh.Session]) -> None:
    # The loop skips its queryables when nothing waits; a peer's fetch must still be seen.
    bus = SwarmBus(sessions[0], SWARM, "tx")
    try:
        assert not bus.queries_waiting()
        # Asked again each second: a get sent before the queryable's declaration reached
        # the peer finds no queryable and is gone (seen once in CI at load).
        deadline = time.monotonic() + 20.0
        while not bus.queries_waiting():
            sessions[1].get(keys.events_query(SWARM), lambda reply: None, timeout=5.0)
            try:
                _wait(bus.queries_waiting, 1.0, "the peer's query to arrive")
            except AssertionError:
                if time.monotonic() > deadline:
                    raise
        assert bus.waiting_queryables()[0][0] is bus.event_queryable
        taken = 0
        while (query := bus.next_query(bus.event_queryable)) is not None:
            taken += 1
            del query
        assert taken >= 1
        assert not bus.queries_waiting()
        assert bus.waiting_queryables() == []
    finally:
        bus.undeclare()
