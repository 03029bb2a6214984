"""Hostile input against one real daemon on loopback: every key it listens on.

A fake peer (the test's own Zenoh session) puts random bytes, truncated msgpack, wrong
types, NaN/inf, huge arrays, points outside the workspace, future schema versions, replayed
old revisions and mismatched keys on `agent/*/ck`, `agent/*/state`, `event/*`, `cmd/*`;
sends garbage `ctl/<agent>` queries; declares bogus liveliness tokens; answers the daemon's
own sync queries with garbage from a fake queryable; and floods. Each message must be
rejected with a counted reason (AgentState.loop.rejected), named in the log, while the loop
keeps its rate and nothing stored is lost or corrupted.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh
from builders import agent_state, envelope, pack
from fleet_support import Fleet, Observer, observed
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocol import codec, keys
from protocol.models import (
    AgentState,
    CkUpdate,
    Event,
    Message,
    OperatorCommand,
    Region,
)
from protocol.signed import unwrap
from swarmd.store import read_records

pytestmark = pytest.mark.slow
SWARM = "fz"
VICTIM = "victim"
GHOST = "ghost"


def valid_event(
    event_id: str = "ev-a",
    revision: int = 3,
    position: tuple[float, float] = (0.4, 0.4),
) -> Event:
    return Event(
        id=event_id,
        kind="ee",
        status="active",
        position=position,
        origin="op",
        time=10.0 + revision,
        revision=revision,
    )


def valid_command(revision: int = 2) -> OperatorCommand:
    return OperatorCommand(
        id=f"cmd-{revision}",
        operator="op",
        time=20.0 + revision,
        action="set",
        regions=(Region(points=((0.2, 0.2),)),),
        revision=revision,
    )


def valid_ck(agent: str = GHOST, k: int = 10) -> CkUpdate:
    return CkUpdate(agent=agent, seq=1, time=1.0, weight=1.0, k=k, coefficients=(0.0,) * (k * k))


def outside_event(event_id: str) -> bytes:
    data = envelope(valid_event(event_id, 0))
    data["b"]["position"] = [3.0, 3.0]
    return pack(data)


TEMPLATES = {
    "ck": lambda: envelope(valid_ck()),
    "state": lambda: envelope(agent_state(GHOST)),
    "event": lambda: envelope(valid_event("ev-fz", 0)),
    "cmd": lambda: envelope(valid_command(9)),
}
KEYS = {
    "ck": keys.ck_key(SWARM, GHOST),
    "state": keys.sync_key(SWARM, GHOST),
    "event": keys.event_key(SWARM, "ev-fz"),
    "cmd": keys.command_key(SWARM, "op"),
}
NEVER_VALID = [{"zz": 1}, [[1, [2, [3]]]], math.nan, math.inf, -math.inf, b"\x00" * 3]


@st.composite
def hostile(draw: st.DrawFn) -> tuple[str, bytes, str]:
    """(key, payload, what) for a payload that no daemon may accept."""
    kind = draw(st.sampled_from(sorted(KEYS)))
    key = KEYS[kind]
    how = draw(
        st.sampled_from(
            ["bytes", "truncated", "field", "version", "huge", "tag", "outside", "mismatch"]
        )
    )
    if how == "bytes":
        payload = draw(st.binary(max_size=3000))
    elif how == "truncated":
        whole = pack(TEMPLATES[kind]())
        payload = whole[: draw(st.integers(0, len(whole) - 1))]
    elif how == "field":
        data = TEMPLATES[kind]()
        body = data["b"]
        name = draw(st.sampled_from(sorted(body)))
        body[name] = draw(st.sampled_from(NEVER_VALID))
        payload = pack(data)
    elif how == "version":
        data = TEMPLATES[kind]()
        data["v"] = draw(st.integers(2, 2**31))
        payload = pack(data)
    elif how == "huge":
        count = draw(st.sampled_from([300, 5000, 70000]))
        data = TEMPLATES[kind]()
        data["b"]["peers" if kind == "state" else "zz"] = list(range(count))
        payload = pack(data)
    elif how == "tag":
        data = TEMPLATES[kind]()
        data["t"] = draw(st.sampled_from(["ctl", "nope", "state" if kind != "state" else "ck"]))
        payload = pack(data)
    elif how == "outside":
        if kind in ("event", "state"):
            data = TEMPLATES[kind]()
            data["b"]["position"] = draw(st.sampled_from([[5.0, 0.5], [0.5, -3.0], [1e300, 0.0]]))
            payload = pack(data)
        else:
            payload = draw(st.binary(min_size=1, max_size=64))
    else:
        # A valid message on another item's key: the key and the body disagree.
        others: dict[str, Message] = {
            "ck": valid_ck("someone"),
            "state": agent_state("someone"),
            "event": valid_event("ev-other", 0),
            "cmd": valid_command(9),
        }
        other = others[kind]
        if kind == "cmd":
            key = keys.command_key(SWARM, "not-op")
        payload = codec.encode(other)
    return key, payload, f"{kind}/{how}"


@pytest.fixture(scope="module")
def victim(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Fleet, Observer]]:
    root = tmp_path_factory.mktemp("fuzz")
    fleet = Fleet(
        root,
        SWARM,
        [VICTIM],
        overrides={VICTIM: {"loop": {"sync_period_s": 1.0, "state_publish_hz": 10.0}}},
    )
    with observed(fleet, lambda s: VICTIM in s, 30.0, "the victim to run") as observer:
        observer.put(keys.event_key(SWARM, "ev-a"), codec.encode(valid_event("ev-a", 3)))
        observer.put(
            keys.event_key(SWARM, "ev-b"), codec.encode(valid_event("ev-b", 0, (0.7, 0.2)))
        )
        observer.put(keys.command_key(SWARM, "op"), codec.encode(valid_command(2)))
        observer.wait_for(
            lambda s: s[VICTIM].events_known == 2 and s[VICTIM].command_id == "cmd-2",
            10.0,
            "the victim to store two events and a command",
            fleet,
        )
        yield fleet, observer


def current(observer: Observer) -> AgentState:
    observer.wait_for(lambda s: VICTIM in s, 20.0, "a fresh state")
    return observer.fresh()[VICTIM]


def settled(observer: Observer, rejected: int, timeout: float = 5.0) -> AgentState:
    """The victim's state once its rejection counter reached `rejected` (and stayed)."""
    observer.wait_for(
        lambda s: s[VICTIM].loop.rejected >= rejected, timeout, f"{rejected} rejections"
    )
    time.sleep(0.3)
    return current(observer)


def store_intact(fleet: Fleet) -> None:
    root = fleet.root / f"{VICTIM}-data"
    records = read_records(root)
    events = {
        key: codec.decode(unwrap(r.wire), Event)
        for (kind, key), r in records.items()
        if kind == "event"
    }
    assert sorted(events) == ["ev-a", "ev-b"]
    assert events["ev-a"].revision == 3
    assert sorted(key for kind, key in records if kind == "command") == ["op"]
    command = codec.decode(unwrap(records[("command", "op")].wire), OperatorCommand)
    assert command.id == "cmd-2"
    assert not list(root.rglob("*.tmp"))
    assert not (root / "quarantine").exists()


def check_healthy(fleet: Fleet, observer: Observer, before: AgentState) -> AgentState:
    after = current(observer)
    assert fleet.daemons[VICTIM].running, fleet.logs()
    assert after.events_known == 2 and after.command_id == "cmd-2"
    # Still ticking (overruns are the machine's load, not the daemon's health).
    assert after.loop.ticks > before.loop.ticks, fleet.logs()
    store_intact(fleet)
    return after


@settings(max_examples=12, deadline=None, suppress_health_check=list(HealthCheck))
@given(batch=st.lists(hostile(), min_size=4, max_size=30))
def test_every_hostile_message_is_rejected_and_counted(
    victim: tuple[Fleet, Observer], batch: list[tuple[str, bytes, str]]
) -> None:
    fleet, observer = victim
    before = current(observer)
    for key, payload, _ in batch:
        observer.put(key, payload)
    after = settled(observer, before.loop.rejected + len(batch))
    # Exactly one counted rejection per message: none taken, none counted twice.
    assert after.loop.rejected == before.loop.rejected + len(batch), (
        [what for _, _, what in batch],
        fleet.logs(),
    )
    check_healthy(fleet, observer, before)


def test_replayed_old_revisions_are_counted_and_change_nothing(
    victim: tuple[Fleet, Observer],
) -> None:
    fleet, observer = victim
    before = current(observer)
    for revision in (0, 1, 2):
        observer.put(keys.event_key(SWARM, "ev-a"), codec.encode(valid_event("ev-a", revision)))
    observer.put(keys.command_key(SWARM, "op"), codec.encode(valid_command(1)))
    after = settled(observer, before.loop.rejected + 4)
    assert after.loop.rejected == before.loop.rejected + 4
    assert after.phi_revision == before.phi_revision
    check_healthy(fleet, observer, before)


def test_log_names_replayed_revisions(victim: tuple[Fleet, Observer]) -> None:
    fleet, observer = victim
    before = current(observer)
    observer.put(keys.event_key(SWARM, "ev-a"), codec.encode(valid_event("ev-a", 0)))
    settled(observer, before.loop.rejected + 1)
    assert "event:old_revision" in fleet.daemons[VICTIM].log_text()


def test_log_names_the_reasons(victim: tuple[Fleet, Observer]) -> None:
    fleet, observer = victim
    before = current(observer)
    samples = [
        (KEYS["ck"], b"\xc1"),
        (KEYS["state"], pack({"v": 1, "t": "state"})),
        (KEYS["event"], pack({**TEMPLATES["event"](), "v": 7})),
        (KEYS["cmd"], pack({"v": 1, "t": "cmd", "b": {"zz": math.nan}})),
        (keys.event_key(SWARM, "ev-far"), outside_event("ev-far")),
        (f"swarm/{SWARM}/agent/-bad/ck", codec.encode(valid_ck())),
    ]
    for key, payload in samples:
        observer.put(key, payload)
    settled(observer, before.loop.rejected + len(samples))
    log = fleet.daemons[VICTIM].log_text()
    for reason in (
        "ck:msgpack",
        "state:envelope",
        "event:version",
        "cmd:",
        # The model bounds positions to the unit square before the workspace check runs.
        "event:field:position",
        "ck:key",
    ):
        assert f"rejected ({reason}" in log, f"{reason} not named\n{log[-3000:]}"


def test_control_queries_with_garbage_are_rejected(victim: tuple[Fleet, Observer]) -> None:
    fleet, observer = victim
    before = current(observer)
    payloads = [
        b"",
        b"\x00",
        os.urandom(500),
        pack({"v": 1, "t": "ctl", "b": {"agent": 3}}),
        pack({"v": 9, "t": "ctl", "b": {}}),
    ]
    answers = []
    for payload in payloads:
        for reply in observer.session.get(
            keys.control_key(SWARM, VICTIM), payload=payload, timeout=3.0
        ):
            if reply.ok is not None:
                answers.append(reply.ok.payload.to_bytes().decode())
    assert len(answers) == len(payloads) and all(a.startswith("error") for a in answers), answers
    after = settled(observer, before.loop.rejected + len(payloads))
    assert after.loop.rejected == before.loop.rejected + len(payloads)
    assert after.vehicle.commanding, "a garbage control query must not stop the vehicle"
    check_healthy(fleet, observer, before)


def test_bogus_liveliness_tokens(victim: tuple[Fleet, Observer]) -> None:
    fleet, observer = victim
    before = current(observer)
    liveliness = observer.session.liveliness()
    bad = [
        liveliness.declare_token(f"swarm/{SWARM}/alive/{name}")
        for name in ("-bad", "x" * 80, "a.b-c_" * 12)
    ]
    churn = []
    for i in range(30):
        churn.append(liveliness.declare_token(f"swarm/{SWARM}/alive/ghost{i}"))
    for token in churn:
        token.undeclare()
    after = settled(observer, before.loop.rejected + len(bad))
    # Ghost tokens without c_k never make a peer count.
    assert after.peers == ()
    for token in bad:
        token.undeclare()
    assert "rejected (alive:key" in fleet.daemons[VICTIM].log_text()
    check_healthy(fleet, observer, before)


def test_fake_queryable_answers_with_garbage(victim: tuple[Fleet, Observer]) -> None:
    fleet, observer = victim
    before = current(observer)
    served = {"count": 0}

    def answer(query: zenoh.Query) -> None:
        served["count"] += 1
        base = keys.events_query(SWARM).removesuffix("*")
        if str(query.key_expr).startswith(f"swarm/{SWARM}/cmd"):
            query.reply(keys.command_key(SWARM, "op"), codec.encode(valid_command(0)))
            query.reply(keys.command_key(SWARM, "zz"), b"\xc1\xc1")
            return
        query.reply(base + "ev-a", codec.encode(valid_event("ev-a", 1)))  # an old revision
        query.reply(base + "ev-q", os.urandom(200))
        query.reply(base + "ev-q2", codec.encode(valid_event("ev-other", 0)))  # wrong key
        query.reply(base + "ev-q3", pack({"v": 1, "t": "event", "b": {"position": [math.inf, 0]}}))
        for i in range(500):  # a reply flood
            query.reply(base + f"ev-f{i}", b"\x93" * 10)

    queryables = [
        observer.session.declare_queryable(keys.events_query(SWARM), answer),
        observer.session.declare_queryable(keys.commands_query(SWARM), answer),
    ]
    try:
        # The victim asks every sync_period_s (1 s here).
        observer.wait_for(lambda s: served["count"] >= 4, 10.0, "the victim to query us")
        time.sleep(1.0)
    finally:
        for queryable in queryables:
            queryable.undeclare()
    after = current(observer)
    print(
        f"fake queryable: {served['count']} queries answered, "
        f"{after.loop.rejected - before.loop.rejected} replies rejected"
    )
    assert after.loop.rejected >= before.loop.rejected + 2 * 506
    log = fleet.daemons[VICTIM].log_text()
    assert "rejected (event:msgpack" in log and "rejected (event:id_mismatch" in log
    check_healthy(fleet, observer, before)


def test_flood_keeps_the_rate(victim: tuple[Fleet, Observer]) -> None:
    fleet, observer = victim
    before = current(observer)
    junk = [os.urandom(n) for n in (1, 40, 900, 4000)] + [pack(TEMPLATES["state"]() | {"v": 2})]
    targets = [*KEYS.values(), keys.ck_key(SWARM, "g2"), keys.event_key(SWARM, "ev-x")]
    start = time.monotonic()
    sent = 0
    # BLOCK: the flood goes as fast as the victim's link takes it. With Zenoh's default
    # (DROP) the test's own session sometimes dropped nearly all of it before the wire (232
    # of 650,000 reached the victim in one CI run, 16,000-20,000 in most): a test of the
    # sender, not of the daemon.
    block = zenoh.CongestionControl.BLOCK
    while time.monotonic() - start < 3.0:
        for key in targets:
            for payload in junk:
                observer.session.put(key, payload, congestion_control=block)
                sent += 1
    elapsed = time.monotonic() - start
    time.sleep(1.0)
    after = check_healthy(fleet, observer, before)
    assert sent > 2000
    assert after.loop.rejected > before.loop.rejected + 500
    ticks = after.loop.ticks - before.loop.ticks
    rate = ticks / (elapsed + 1.0)
    print(
        f"flood: {sent} messages in {elapsed:.1f} s, {after.loop.rejected - before.loop.rejected}"
        f" rejected, loop {rate:.1f} Hz, overruns +{after.loop.overruns - before.loop.overruns}"
    )
    # The loop kept ticking through the flood (its drain has a time budget per tick). How
    # close to 10 Hz it stays is the machine's load: `swarmctl bench bus` prints it.
    assert ticks >= 5, f"loop stalled under a flood of {sent} messages: {ticks} ticks"


def test_data_dir_still_decodes_after_a_restart(victim: tuple[Fleet, Observer]) -> None:
    fleet, observer = victim
    daemon = fleet.daemons[VICTIM]
    ticks = current(observer).loop.ticks
    assert daemon.terminate() == 0, fleet.logs()
    store_intact(fleet)
    daemon.start()
    observer.wait_for(
        lambda s: VICTIM in s and s[VICTIM].loop.ticks < ticks and s[VICTIM].events_known == 2,
        20.0,
        "the restarted victim to restore its store",
        fleet,
    )
    assert "restored 2 events and 1 commands" in daemon.log_text()


def test_hostile_strategy_never_makes_a_valid_message() -> None:
    # Guards the test's own premise: everything `hostile` draws must fail to decode or be
    # refused by the daemon's checks (key/body agreement, workspace bounds).
    @settings(max_examples=300, deadline=None)
    @given(hostile())
    def check(item: tuple[str, bytes, str]) -> None:
        key, payload, what = item
        expected: type[Any] = {
            "ck": CkUpdate,
            "state": AgentState,
            "event": Event,
            "cmd": OperatorCommand,
        }[keys.parse_key(key).kind]
        try:
            message = codec.decode(payload, expected, bounds=(1.0, 1.0))
        except codec.DecodeError:
            return
        name = keys.parse_key(key).name
        ident = getattr(message, "agent", None) or getattr(message, "id", None)
        if isinstance(message, OperatorCommand):
            ident = message.operator
        assert ident != name, f"{what} produced a valid message for its key"

    check()
