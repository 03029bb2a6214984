"""Properties of the core that no hand-picked sequence can show.

* `feed` is total: any bytes on any key, any time, never raise, and a rejected input leaves
  the books and the target exactly as they were.
* Replicas converge: any interleaving of valid and invalid inputs, delivered to two cores in
  different orders, leaves both with the same books and the same phi_k.
"""

from __future__ import annotations

import msgpack
import numpy as np
from core_inputs import SWARM, command, event, put_command, put_event, settings, tick
from hypothesis import HealthCheck, given
from hypothesis import settings as hsettings
from hypothesis import strategies as st

from protocol import codec, keys
from protocol.models import Zone
from swarmd.books import books_digest
from swarmd.core import AgentCore
from swarmd.effects import Rejected
from swarmd.inputs import LinkChange, Received, Via

key_parts = st.sampled_from(
    [
        "swarm",
        SWARM,
        "other",
        "agent",
        "a1",
        "a2",
        "ck",
        "state",
        "event",
        "cmd",
        "ctl",
        "zone",
        "*",
        "**",
        "alive",
        "ev1",
        "op1",
        "",
        "$*",
        "query",
    ]
)
keys_any = st.one_of(
    st.lists(key_parts, min_size=0, max_size=6).map("/".join),
    st.text(max_size=80),
)
junk = st.one_of(
    st.binary(max_size=300),
    st.builds(
        lambda body: msgpack.packb(body, use_bin_type=True),
        st.recursive(
            st.none()
            | st.booleans()
            | st.integers(-(2**63), 2**64 - 1)
            | st.floats()
            | st.text(max_size=10),
            lambda inner: (
                st.lists(inner, max_size=4)
                | st.dictionaries(st.text(max_size=4), inner, max_size=4)
            ),
            max_leaves=12,
        ),
    ),
)
times = st.floats(allow_nan=True, allow_infinity=True)


@st.composite
def received(draw: st.DrawFn) -> Received:
    via: Via = draw(st.sampled_from(["put", "reply", "query"]))
    return Received(draw(keys_any), draw(junk), draw(times), via)


def books(core: AgentCore) -> tuple[object, object, object]:
    return core.events.all(), core.commands.latest(), core.zones.all()


@hsettings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(received(), st.builds(LinkChange, keys_any, st.booleans(), times))))
def test_feed_never_raises_and_rejections_change_nothing(inputs: list[object]) -> None:
    core = AgentCore(settings())
    core.feed(put_event(event("base")))
    core.feed(tick(0.0))
    for item in inputs:
        before = (books(core), core.phik.copy(), core.phi_revision)
        effects = core.feed(item)  # type: ignore[arg-type]
        assert isinstance(effects, list)
        if effects and all(isinstance(e, Rejected) for e in effects):
            assert (books(core), core.phi_revision) == (before[0], before[2])
            assert np.array_equal(core.phik, before[1])
            assert all(isinstance(e, Rejected) and ":" in e.reason for e in effects)
    effects = core.feed(tick(1.0))
    assert not any(isinstance(e, Rejected) for e in effects)


valid_events = st.builds(
    lambda i, rev, kind, status, x, y: event(
        f"e{i}", revision=rev, kind=kind, status=status, position=(x, y)
    ),
    st.integers(0, 3),
    st.integers(0, 3),
    st.sampled_from(["ee", "dd"]),
    st.sampled_from(["active", "cleared"]),
    st.floats(0, 1),
    st.floats(0, 1),
)
valid_commands = st.builds(
    lambda rev, operator, action: command(rev, operator, action),
    st.integers(0, 3),
    st.sampled_from(["op1", "op2"]),
    st.sampled_from(["set", "clear"]),
)
valid_zones = st.builds(
    lambda i, rev, status, x, y: Zone(
        id=f"z{i}",
        polygon=((x, y), (min(x + 0.2, 1.0), y), (x, min(y + 0.2, 1.0))),
        status=status,
        operator="op1",
        time=300.0 + rev,
        revision=rev,
    ),
    st.integers(0, 2),
    st.integers(0, 3),
    st.sampled_from(["active", "cleared"]),
    st.floats(0, 0.9),
    st.floats(0, 0.9),
)
deliveries = st.one_of(
    valid_zones.map(lambda z: Received(keys.zone_key(SWARM, z.id), codec.encode(z), 0.0)),
    valid_events.map(put_event),
    valid_commands.map(put_command),
    st.builds(
        lambda key, payload: Received(key, payload, 0.0),
        st.sampled_from([keys.event_key(SWARM, "e1"), keys.command_key(SWARM, "op1")]),
        junk,
    ),
    # A valid message on the wrong key.
    valid_events.map(lambda e: Received(keys.event_key(SWARM, "zz"), codec.encode(e), 0.0)),
)


@hsettings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(deliveries, max_size=30), st.randoms(use_true_random=False))
def test_two_replicas_in_any_order_hold_the_same_books(inputs: list[Received], rng: object) -> None:
    shuffled = list(inputs)
    rng.shuffle(shuffled)  # type: ignore[attr-defined]
    first, second = AgentCore(settings()), AgentCore(settings(agent="a2"))
    for n, item in enumerate(inputs):
        first.feed(item)
        if n % 7 == 0:
            first.feed(tick(n * 0.1))
    for item in shuffled:
        second.feed(item)
    first.feed(tick(100.0))
    second.feed(tick(100.0))
    assert books(first) == books(second)
    assert np.array_equal(first.phik, second.phik)
    # The gossiped digest, kept change by change, is the digest of the books.
    expected = books_digest(first.events, first.commands, first.zones.all())
    assert first.digest() == second.digest() == expected
