"""Which peers count in the swarm's c_k, from liveliness and c_k arrival. No I/O, no clock.

A peer counts while its c_k is fresh (received within `timeout` seconds) and, when the shell
tracks liveliness (`use_liveliness`), while its token is alive. A peer that drops stops
counting; one that comes back counts again. Nothing assumes a swarm size or an ordering.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agents.basis import FloatArray


@dataclass
class Peer:
    agent: str
    alive: bool = False
    coefficients: FloatArray | None = None
    weight: float = 0.0
    seq: int = -1
    sent_time: float = 0.0
    received: float = float("-inf")
    role: str | None = None
    position: tuple[float, float] | None = None
    state_received: float = float("-inf")


class PeerTable:
    def __init__(self, own_agent: str, timeout: float, k: int, use_liveliness: bool = True) -> None:
        if timeout <= 0:
            raise ValueError(f"peer timeout must be > 0 s, got {timeout}")
        self.own_agent = own_agent
        self.timeout = timeout
        self.k = k
        self.use_liveliness = use_liveliness
        self._peers: dict[str, Peer] = {}

    def _peer(self, agent: str) -> Peer:
        peer = self._peers.get(agent)
        if peer is None:
            peer = self._peers[agent] = Peer(agent)
        return peer

    def alive(self, agent: str, alive: bool) -> None:
        if agent == self.own_agent:
            return
        peer = self._peer(agent)
        if peer.alive and not alive:
            # A peer that went away may come back as a fresh process counting from seq 0.
            peer.seq = -1
            peer.coefficients = None
        peer.alive = alive

    def accept_ck(
        self,
        agent: str,
        seq: int,
        sent_time: float,
        weight: float,
        coefficients: FloatArray,
        now: float,
    ) -> str | None:
        """Store a peer's c_k; return None if taken, else the reason it was not."""
        if agent == self.own_agent:
            return "own_agent_id"
        if coefficients.shape != (self.k, self.k):
            return "k_mismatch"
        peer = self._peer(agent)
        fresh = now - peer.received <= self.timeout
        if fresh and seq <= peer.seq:
            return "stale_seq"
        peer.seq = seq
        peer.sent_time = sent_time
        peer.weight = weight
        peer.coefficients = np.array(coefficients, dtype=np.float64)
        peer.received = now
        return None

    def note_state(self, agent: str, role: str, position: tuple[float, float], now: float) -> None:
        if agent == self.own_agent:
            return
        peer = self._peer(agent)
        peer.role = role
        peer.position = position
        peer.state_received = now

    def counting(self, now: float) -> list[Peer]:
        """Peers whose statistics count now, sorted by id so sums are order-independent."""
        out = []
        for agent in sorted(self._peers):
            peer = self._peers[agent]
            if peer.coefficients is None or now - peer.received > self.timeout:
                continue
            if self.use_liveliness and not peer.alive:
                continue
            out.append(peer)
        return out

    def known(self) -> list[Peer]:
        return [self._peers[a] for a in sorted(self._peers)]
