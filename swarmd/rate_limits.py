"""Per-origin rate limits: token buckets on what peers push, so no origin can flood the loop.

Pure logic, no clock: the core passes the input's `now` (seconds, the shell's monotonic
clock). A bucket holds up to `burst` tokens and refills at `rate` tokens per second; each
admitted message takes one. What is limited:

==================  ===================================  ==========================
what                per                                  default (sustained, burst)
==================  ===================================  ==========================
events pushed       the event's origin (robot/operator)  5 per s, 200
commands pushed     the operator                         1 per s, 20
control requests    the operator                         2 per s, 20
==================  ===================================  ==========================

Physical sense: a robot's perception reports a few events a second sustained, and may
report a field of discoveries at once (the burst); an operator sends a command or a control
request every few seconds, bursts when they fix a mistake.

Only pushes are limited (a put on the message's own key or a peer's relay of it), and only
those that would change the books (a duplicate costs no token). Replies to this robot's own
anti-entropy fetches and messages from this robot's local processes are never limited: a
fetch happens only when a digest differs or the sync period passes (at most every few
seconds, bounded by `swarmd.gossip.MIN_FETCH_INTERVAL_S`), so that path cannot flood the
loop, and it is how everything one robot stored reaches every other robot. A push refused
here is therefore never a permanent divergence: if any robot of the swarm stored it (its
originator, or a peer whose bucket had a token), the others' digests differ from that
robot's and they fetch it.

The table of origins is bounded (`MAX_ORIGINS`): past it, every new origin shares one
bucket, so forging many origin names (possible only in an unsigned swarm, where the origin
is a claim) buys no more than one origin's rate.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

EVENT_RATE_HZ = 5.0
EVENT_BURST = 200.0
COMMAND_RATE_HZ = 1.0
COMMAND_BURST = 20.0
CONTROL_RATE_HZ = 2.0
CONTROL_BURST = 20.0

MAX_ORIGINS = 1024
"""Own buckets one limiter keeps; origins past it share one more, `OVERFLOW_ORIGIN`."""

OVERFLOW_ORIGIN = "\0overflow"
"""The shared bucket's key (no origin name can contain NUL)."""

_SCAN = 32


@dataclass(frozen=True)
class RateLimit:
    """`rate` tokens per second (> 0, finite), at most `burst` (>= 1) banked."""

    rate: float
    burst: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise ValueError(f"rate must be a positive finite number per second, got {self.rate}")
        if not (math.isfinite(self.burst) and self.burst >= 1):
            raise ValueError(f"burst must be a finite number >= 1, got {self.burst}")


class OriginLimiter:
    """Token buckets by origin name; `take` answers whether one more message may pass."""

    def __init__(self, limit: RateLimit, max_origins: int = MAX_ORIGINS) -> None:
        if max_origins < 1:
            raise ValueError(f"max_origins must be >= 1, got {max_origins}")
        self.limit = limit
        self.max_origins = max_origins
        self.buckets: dict[str, tuple[float, float]] = {}
        """origin -> (tokens, when they were counted)."""
        self.limited = 0
        """Messages refused so far."""

    def take(self, origin: str, now: float) -> bool:
        """Take a token from `origin`'s bucket at `now` (s); False (and counted) if empty.

        A bucket first seen starts full. Time that runs backwards (a replayed log, a shell's
        bug) refills nothing and never raises.
        """
        key = origin if origin in self.buckets else self._room_for(origin, now)
        tokens, then = self.buckets.get(key, (self.limit.burst, now))
        if math.isfinite(now) and now > then:
            tokens = min(self.limit.burst, tokens + (now - then) * self.limit.rate)
            then = now
        if tokens < 1.0:
            self.buckets[key] = (tokens, then)
            self.limited += 1
            return False
        self.buckets[key] = (tokens - 1.0, then)
        return True

    def _room_for(self, origin: str, now: float) -> str:
        """The key a new origin's bucket goes under: its own while there is room (a full
        bucket, which would admit the same as a fresh one, is forgotten to make room)."""
        if len(self.buckets) < self.max_origins:
            return origin
        # The oldest entries only (insertion order), so a flood of new names costs O(1) each.
        for key, (tokens, then) in itertools.islice(self.buckets.items(), _SCAN):
            refilled = tokens + max(0.0, now - then) * self.limit.rate
            if key != OVERFLOW_ORIGIN and refilled >= self.limit.burst:
                del self.buckets[key]
                return origin
        return OVERFLOW_ORIGIN


__all__ = [
    "COMMAND_BURST",
    "COMMAND_RATE_HZ",
    "CONTROL_BURST",
    "CONTROL_RATE_HZ",
    "EVENT_BURST",
    "EVENT_RATE_HZ",
    "MAX_ORIGINS",
    "OriginLimiter",
    "RateLimit",
]
