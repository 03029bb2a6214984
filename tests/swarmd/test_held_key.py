"""`held_key`: which received bytes are compared with what the core holds (duplicates found
without decoding). Its fast refusal of states and c_k must not change a single answer."""

from __future__ import annotations

import pytest

from swarmd.admission import held_key


def _reference(
    key: str, payload: bytes, swarm: str, agent: str
) -> tuple[tuple[str, str], bytes] | None:
    """`held_key` as it was before the fast refusal (round 4)."""
    parts = key.split("/")
    if len(parts) < 4 or parts[0] != "swarm" or parts[1] != swarm:
        return None
    if len(parts) == 5 and parts[2] == "agent" and parts[4] == "relay":
        if parts[3] == agent:
            return None
        inner_key, sep, payload = payload.partition(b"\0")
        if not sep or inner_key.count(b"/") != 3:
            return None
        parts = inner_key.decode("ascii", "replace").split("/")
        if parts[0] != "swarm" or parts[1] != swarm:
            return None
    if len(parts) != 4 or parts[2] not in ("event", "cmd"):
        return None
    return (parts[2], parts[3]), payload


KEYS = [
    "swarm/s/event/e1",
    "swarm/s/cmd/alice",
    "swarm/s/event/e1/extra",
    "swarm/s/event",
    "swarm/t/event/e1",
    "swarm/s/agent/a2/state",
    "swarm/s/agent/a2/ck",
    "swarm/s/agent/a2/near/3/4",
    "swarm/s/agent/a2/relay",
    "swarm/s/agent/a1/relay",
    "swarm/s/agent/a2/relay/x",
    "swarm/s/zone/z1",
    "swarm/s/eventx/e1",
    "swarm/s/x/event/",
    "/event/",
    "",
    "swarm/s/cmd/",
]
PAYLOADS = [
    b"",
    b"\x81\xa1v\x01",
    b"swarm/s/event/e9\0body",
    b"swarm/s/cmd/bob\0body",
    b"swarm/t/event/e9\0body",
    b"swarm/s/agent/a3/state\0body",
    b"swarm/s/event\0body",
    b"no separator",
]


@pytest.mark.parametrize("key", KEYS)
def test_held_key_gives_the_answers_it_gave_before(key: str) -> None:
    for payload in PAYLOADS:
        assert held_key(key, payload, "s", "a1") == _reference(key, payload, "s", "a1")


def test_an_event_and_a_relayed_command_are_held_keys() -> None:
    assert held_key("swarm/s/event/e1", b"x", "s", "a1") == (("event", "e1"), b"x")
    relayed = held_key("swarm/s/agent/a2/relay", b"swarm/s/cmd/bob\0y", "s", "a1")
    assert relayed == (("cmd", "bob"), b"y")
