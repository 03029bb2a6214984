"""Which peers count in the swarm's c_k, from c_k arrival and liveliness. No I/O, no clock.

A peer counts while its c_k is fresh (received within `timeout` seconds). Liveliness only
makes a drop fast: when a peer's token goes away (`use_liveliness`), its statistics stop
counting at once, and c_k that was still in flight is refused for `LEFT_GRACE_S`. A peer is
never required to show a token to count, because after a healed partition tokens were
measured to reappear seconds after the data does (zenoh 1.10); and a token proves no more
than a c_k does. One that comes back counts again. Nothing assumes a swarm size or an
ordering.

What a peer may claim is bounded, so one bad or hostile sender cannot poison the swarm's
statistics: coefficients within what a time average of the basis can reach, a weight no
larger than statistics can honestly carry, sequence numbers that advance by bounded steps,
and a table of at most `max_peers` entries (peers long silent and not alive are forgotten
first).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agents.basis import FloatArray
from protocol import limits

_max = np.maximum.reduce  # ndarray.max without its Python wrapper (per c_k)

MAX_PEERS = 256
"""Largest number of peers one agent tracks (the protocol's `MAX_PEERS`)."""

MAX_SEQ_STEP = limits.MAX_SEQ_STEP
"""Largest forward jump of a fresh peer's sequence number between two of its messages
(`protocol.limits.check_seq`); a bigger jump is a forged message trying to lock the real
sender out."""

LEFT_GRACE_S = 0.5
"""After a peer's token goes away, c_k still in flight from it is refused this long."""

FORGET_AFTER_S = 60.0
"""A peer neither alive nor heard from for this long may be forgotten to make room."""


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
    left_at: float = float("-inf")

    def last_heard(self) -> float:
        return max(self.received, self.state_received)


class PeerTable:
    def __init__(
        self,
        own_agent: str,
        timeout: float,
        k: int,
        use_liveliness: bool = True,
        *,
        coefficient_bound: float = float("inf"),
        max_weight: float = float("inf"),
        max_peers: int = MAX_PEERS,
    ) -> None:
        if timeout <= 0:
            raise ValueError(f"peer timeout must be > 0 s, got {timeout}")
        if max_peers < 1:
            raise ValueError(f"max_peers must be >= 1, got {max_peers}")
        self.own_agent = own_agent
        self.timeout = timeout
        self.k = k
        self.use_liveliness = use_liveliness
        self.coefficient_bound = coefficient_bound
        self.max_weight = max_weight
        self.max_peers = max_peers
        self._peers: dict[str, Peer] = {}
        self._clock = float("-inf")

    def _peer(self, agent: str) -> Peer | None:
        """The peer's entry, made if there is room (or room can be made); else None."""
        peer = self._peers.get(agent)
        if peer is not None:
            return peer
        if len(self._peers) >= self.max_peers and not self._forget_one():
            return None
        peer = self._peers[agent] = Peer(agent)
        return peer

    def _forget_one(self) -> bool:
        idle = [
            p
            for p in self._peers.values()
            if not p.alive and self._clock - p.last_heard() > FORGET_AFTER_S
        ]
        if not idle:
            return False
        oldest = min(idle, key=lambda p: (p.last_heard(), p.agent))
        del self._peers[oldest.agent]
        return True

    def alive(self, agent: str, alive: bool, now: float) -> str | None:
        """Note a liveliness change; the rejection reason, or None when taken."""
        self._clock = max(self._clock, now)
        if agent == self.own_agent:
            return "own_agent_id"
        if not alive and agent not in self._peers:
            return None
        peer = self._peer(agent)
        if peer is None:
            return "table_full"
        if peer.alive and not alive:
            # Stop counting it now; a restarted process comes back counting from seq 0.
            peer.seq = -1
            peer.coefficients = None
            peer.left_at = now
        peer.alive = alive
        return None

    def accept_ck(
        self,
        agent: str,
        seq: int,
        sent_time: float,
        weight: float,
        coefficients: FloatArray,
        now: float,
    ) -> str | None:
        """Store a peer's c_k; return None if taken, else the reason it was not.

        Checks everything before changing anything, so a rejected c_k leaves the table as
        it was. A taken c_k's `coefficients` (K, K) are kept as they are, not copied: the
        caller hands over an array nobody writes to afterwards.
        """
        self._clock = max(self._clock, now)
        if agent == self.own_agent:
            return "own_agent_id"
        if coefficients.shape != (self.k, self.k):
            return "k_mismatch"
        # One pass: a NaN or an infinity makes the largest magnitude NaN or inf.
        largest = float(_max(np.abs(coefficients), None))
        if not (math.isfinite(largest) and largest <= self.coefficient_bound):
            return "coefficients_out_of_bounds"
        if weight > self.max_weight:
            return "weight_out_of_bounds"
        current = self._peers.get(agent)
        if self.use_liveliness and current is not None and now - current.left_at < LEFT_GRACE_S:
            return "just_left"
        if current is not None and current.seq >= 0 and now - current.received <= self.timeout:
            step = limits.check_seq(current.seq, seq)
            if step is not None:
                return "stale_seq" if step == "stale" else step
        peer = self._peer(agent)
        if peer is None:
            return "table_full"
        peer.seq = seq
        peer.sent_time = sent_time
        peer.weight = weight
        # Kept as given (no copy per c_k): the core's array is fresh from `as_array`.
        peer.coefficients = np.asarray(coefficients, dtype=np.float64)
        peer.received = now
        return None

    def note_state(self, agent: str, role: str, position: tuple[float, float], now: float) -> None:
        self._clock = max(self._clock, now)
        if agent == self.own_agent:
            return
        peer = self._peer(agent)
        if peer is None:
            return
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
            out.append(peer)
        return out

    def known(self) -> list[Peer]:
        return [self._peers[a] for a in sorted(self._peers)]

    def __len__(self) -> int:
        return len(self._peers)
