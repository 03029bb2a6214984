"""Absurd but well-typed values in every field this change added or bounded: each is
refused with a counted, specific reason, nothing stored changes, and the core ticks on."""

from __future__ import annotations

from typing import Any

import msgpack
import pytest
from core_inputs import SWARM, ck, command, event, settings, tick

from protocol import codec, keys
from protocol.models import ControlRequest
from swarmd.admission import relay_payload
from swarmd.core import AgentCore
from swarmd.effects import Drive, Rejected
from swarmd.inputs import Received

HUGE = 1e308
TINY = 1e-300
FAR_FUTURE = 1e300
WRAP = 2**63


def edited(message: Any, **fields: Any) -> bytes:
    """The message's wire bytes with body fields replaced (past what the models admit)."""
    envelope = msgpack.unpackb(codec.encode(message), raw=False)
    envelope["b"].update(fields)
    packed: bytes = msgpack.packb(envelope, use_bin_type=True)
    return packed


EVENT_KEY = keys.event_key(SWARM, "ev1")
CK_KEY = keys.ck_key(SWARM, "a2")
CMD_KEY = keys.command_key(SWARM, "op1")
ABSURD = [
    ("event sigma 1e-300", EVENT_KEY, edited(event(), sigma=[TINY, TINY])),
    ("event sigma 1e308", EVENT_KEY, edited(event(), sigma=[HUGE, HUGE])),
    ("event weight 1e308", EVENT_KEY, edited(event(), weight=HUGE)),
    ("event weight 1e-300", EVENT_KEY, edited(event(), weight=TINY)),
    ("event time in the far future", EVENT_KEY, edited(event(), time=FAR_FUTURE)),
    ("event revision 2**63", EVENT_KEY, edited(event(), revision=WRAP)),
    ("event position 1e308", EVENT_KEY, edited(event(), position=[HUGE, 0.5])),
    ("command weight 1e308", CMD_KEY, edited(command(), weight=HUGE)),
    ("command revision 2**63", CMD_KEY, edited(command(), revision=WRAP)),
    ("c_k seq 2**63", CK_KEY, edited(ck(), seq=WRAP)),
    ("c_k weight 1e308", CK_KEY, edited(ck(), weight=HUGE)),
    ("c_k time in the far future", CK_KEY, edited(ck(), time=FAR_FUTURE)),
    ("c_k plan_dt 1e-300", CK_KEY, edited(ck(), plan_dt=TINY)),
    ("c_k plan point 2**63", CK_KEY, edited(ck(), plan=[WRAP, 0])),
    ("c_k plan of 10,000 points", CK_KEY, edited(ck(), plan=[0] * 20_000)),
]


@pytest.mark.parametrize(("what", "key", "payload"), ABSURD, ids=[a[0] for a in ABSURD])
def test_an_absurd_value_is_refused_and_the_core_lives_on(
    what: str, key: str, payload: bytes
) -> None:
    core = AgentCore(settings())
    core.feed(tick(0.0))
    books = (core.events.all(), core.commands.latest())
    for via in ("put", "reply"):
        item = Received(key, payload, 0.05, via)
        effects = core.feed(item)
        if via == "reply" and key == CK_KEY:
            assert [type(e) for e in effects] == [Rejected]  # c_k never comes as a reply
            continue
        assert len(effects) == 1 and isinstance(effects[0], Rejected), (what, effects)
        assert effects[0].reason.split(":")[0] in ("event", "cmd", "ck"), effects[0].reason
        relayed = Received(keys.relay_key(SWARM, "a3"), relay_payload(key, payload), 0.06)
        if key != CK_KEY:
            assert all(isinstance(e, Rejected) for e in core.feed(relayed))
    assert (core.events.all(), core.commands.latest()) == books
    effects = core.feed(tick(0.1))
    assert isinstance(effects[0], Drive) and not effects[0].command.stop
    assert not [e for e in effects if isinstance(e, Rejected)]


def test_absurd_framing_and_control_values_are_refused() -> None:
    core = AgentCore(settings())
    relay = keys.relay_key(SWARM, "a3")
    control = keys.control_key(SWARM, "a1")
    hold = ControlRequest(agent="a1", operator="op1", time=1.0, action="hold")
    cases = [
        Received(relay, b"k" * 100_000 + b"\0" + codec.encode(event()), 0.0),
        Received(relay, relay_payload(EVENT_KEY, b"\xff" * 70_000), 0.0),
        Received(control, edited(hold, time=FAR_FUTURE), 0.0, "query"),
        Received(control, edited(hold, time=HUGE), 0.0, "query"),
        Received(EVENT_KEY, codec.encode(event()), HUGE),  # an absurd receive time
    ]
    for item in cases[:-1]:
        effects = core.feed(item)
        assert isinstance(effects[0], Rejected), (item.key, effects)
    core.feed(cases[-1])  # taken or refused, but never raised
    assert isinstance(core.feed(tick(0.1))[0], Drive)
