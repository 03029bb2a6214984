"""Per-origin rate limits: pushes beyond an origin's rate are counted rejections that change
nothing, and anti-entropy (replies to our fetch) still brings every event in."""

from __future__ import annotations

import math

import pytest
from core_inputs import SWARM, event, put_event, settings

from protocol import codec, keys
from swarmd.core import AgentCore
from swarmd.effects import Persist, Rejected
from swarmd.inputs import Received
from swarmd.rate_limits import OVERFLOW_ORIGIN, OriginLimiter, RateLimit


def test_bucket_admits_its_burst_then_its_rate() -> None:
    limiter = OriginLimiter(RateLimit(rate=5.0, burst=10.0))
    assert sum(limiter.take("r1", 0.0) for _ in range(50)) == 10
    assert limiter.limited == 40
    # Two seconds later: ten more tokens (5 per s), never more than the burst.
    assert sum(limiter.take("r1", 2.0) for _ in range(50)) == 10
    assert sum(limiter.take("r1", 1000.0) for _ in range(50)) == 10
    # Another origin has its own bucket.
    assert limiter.take("r2", 1000.0)


@pytest.mark.parametrize("now", [math.nan, -math.inf, math.inf, -1e300, 1e300])
def test_absurd_clocks_never_raise_nor_refill(now: float) -> None:
    limiter = OriginLimiter(RateLimit(rate=1.0, burst=2.0))
    assert limiter.take("r1", 0.0) and limiter.take("r1", 0.0)
    limiter.take("r1", now)
    limiter.take("r1", -5.0)  # time running backwards refills nothing
    assert not limiter.take("r1", 0.0)


def test_origin_table_is_bounded_and_forged_names_share_one_bucket() -> None:
    limiter = OriginLimiter(RateLimit(rate=1.0, burst=1.0), max_origins=8)
    admitted = sum(limiter.take(f"forged{i}", 0.0) for i in range(1000))
    assert len(limiter.buckets) <= 8 + 1  # and the shared one
    assert OVERFLOW_ORIGIN in limiter.buckets
    assert admitted <= 8 + 1


def test_bad_limits_are_refused() -> None:
    for rate, burst in ((0.0, 1.0), (math.nan, 1.0), (1.0, 0.5), (1.0, math.inf)):
        with pytest.raises(ValueError):
            RateLimit(rate, burst)


def _flood(count: int, origin: str = "r9") -> list[Received]:
    items = []
    for i in range(count):
        message = event(f"f{i:05d}", kind="dd", position=(0.1 + 0.8 * i / count, 0.5))
        message = message.model_copy(update={"origin": origin})
        items.append(put_event(message, now=1.0 + i * 1e-4))
    return items


def test_a_flood_from_one_origin_is_limited_and_changes_nothing_then_fetched() -> None:
    core = AgentCore(settings(event_rate_hz=5.0, event_burst=50.0))
    flood = _flood(400)
    reasons: dict[str, int] = {}
    for item in flood:
        for effect in core.feed(item):
            if isinstance(effect, Rejected):
                reasons[effect.reason] = reasons.get(effect.reason, 0) + 1
    assert len(core.events) == 50
    assert reasons == {"event:rate_limited": 350}
    digest = core.digest()
    # A limited push changed nothing: the digest is what the 50 admitted make it.
    before = core.digest()
    core.feed(flood[-1])
    assert core.digest() == before == digest
    # The same events as replies to our own fetch are never limited: all are stored.
    persisted = 0
    for item in flood:
        reply = Received(item.key, item.payload, 2.0, "reply")
        persisted += sum(isinstance(e, Persist) for e in core.feed(reply))
    assert persisted == 350
    assert len(core.events) == 400


def test_duplicates_cost_no_token() -> None:
    core = AgentCore(settings(event_rate_hz=1.0, event_burst=3.0))
    first = _flood(1)[0]
    for _ in range(100):
        core.feed(first)
    fresh = _flood(3)[1:]
    assert all(not any(isinstance(e, Rejected) for e in core.feed(item)) for item in fresh)
    assert len(core.events) == 3


def test_a_relayed_event_counts_against_its_origin_not_the_relayer() -> None:
    core = AgentCore(settings(event_rate_hz=1.0, event_burst=2.0))
    flood = _flood(5)
    relayed = [
        Received(keys.relay_key(SWARM, f"peer{i}"), item.key.encode() + b"\0" + item.payload, 1.0)
        for i, item in enumerate(flood)
    ]
    outcomes = [core.feed(item) for item in relayed]
    limited = sum(
        any(getattr(e, "reason", "") == "event:rate_limited" for e in o) for o in outcomes
    )
    assert limited == 3
    assert len(core.events) == 2
    assert codec.encode(core.events.all()[0])  # what was admitted is intact
