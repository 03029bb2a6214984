"""The core in h11's style: drive one `AgentCore` with inputs, assert its effects after each.

No sockets, no sleeps, no clock: every input carries its own time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from core_inputs import (
    ME,
    SWARM,
    alive,
    ck,
    command,
    event,
    put_ck,
    put_command,
    put_event,
    settings,
    tick,
)

from protocol import codec, keys
from protocol.models import AgentState, CkUpdate, ControlRequest
from swarmd.core import AgentCore
from swarmd.effects import Control, Drive, Fetch, Log, Persist, Publish, Rejected, Relay, Reply
from swarmd.inputs import Received
from swarmd.loop_schedule import RECOMPOSE_SPACING


def kinds(effects: Sequence[object]) -> list[str]:
    return [type(e).__name__ for e in effects]


def reasons(effects: Sequence[object]) -> list[str]:
    return [e.reason for e in effects if isinstance(e, Rejected)]


def test_a_new_event_is_persisted_logged_and_acted_on_at_once(core: AgentCore) -> None:
    core.feed(tick(0.0))
    before = core.phi_revision
    effects = core.feed(put_event(event(), now=0.05))
    # A put from its originator is not relayed: it reached whoever the originator reaches.
    assert kinds(effects) == ["Persist", "Log", "Publish"]
    assert isinstance(effects[0], Persist) and effects[0].record == event()
    published = effects[2]
    assert isinstance(published, Publish) and isinstance(published.message, AgentState)
    assert published.key == keys.state_key(SWARM, ME)
    assert core.phi_revision == before + 1 and published.message.phi_revision == before + 1
    # The same event again changes nothing and asks for nothing.
    assert core.feed(put_event(event(), now=0.06)) == []


def test_an_older_revision_is_rejected_and_changes_nothing(core: AgentCore) -> None:
    core.feed(put_event(event(revision=3)))
    phik = core.phik.copy()
    effects = core.feed(put_event(event(revision=2, kind="dd")))
    assert reasons(effects) == ["event:old_revision"] and len(effects) == 1
    assert core.events.get("ev1") == event(revision=3)
    assert (core.phik == phik).all()


def test_a_clear_supersedes_and_the_target_follows(core: AgentCore) -> None:
    core.feed(tick(0.0))
    core.feed(put_event(event(revision=0)))
    attracted = core.phik.copy()
    core.feed(tick(0.1))
    effects = core.feed(put_event(event(revision=1, status="cleared"), now=0.15))
    assert kinds(effects)[:2] == ["Persist", "Log"]
    assert not (core.phik == attracted).all()
    assert core.events.active() == []


def test_every_kind_of_garbage_gets_one_specific_rejection(core: AgentCore) -> None:
    good = codec.encode(event())
    cases = {
        ("swarm/s1/event/ev1", b"\xff\x00junk"): "event:msgpack",
        ("swarm/other/event/ev1", good): "event:key",
        ("swarm/s1/event/ev2", good): "event:id_mismatch",
        ("swarm/s1/agent/a1/ck", codec.encode(ck(agent=ME))): "own_agent_key",
        ("swarm/s1/agent/a3/ck", codec.encode(ck(agent="a2"))): "ck:agent_mismatch",
        ("swarm/s1/cmd/op2", codec.encode(command())): "cmd:operator_mismatch",
        ("swarm/s1/ctl/a1", good): "put:key",
        ("swarm/s1/event/*", good): "event:key",
        ("swarm/s1/agent/-x/ck", good): "ck:key",
        ("not/ours", good): "put:key",
    }
    for (key, payload), reason in cases.items():
        effects = core.feed(Received(key, payload, 0.0))
        assert reasons(effects) == [reason], (key, effects)
        assert len(effects) == 1
    assert len(core.events) == 0 and core.commands.latest() == []


def test_a_reply_on_a_ck_key_is_refused(core: AgentCore) -> None:
    effects = core.feed(Received(keys.ck_key(SWARM, "a2"), codec.encode(ck()), 0.0, "reply"))
    assert reasons(effects) == ["reply:key"]


def test_an_event_outside_the_workspace_is_rejected() -> None:
    from swarmd.workspace import Workspace

    core = AgentCore(settings(workspace=Workspace(20.0, 10.0)))  # [0, 1] x [0, 0.5]
    outside = event(position=(0.5, 0.53))  # inside the codec's 5 % margin, outside the field
    assert reasons(core.feed(put_event(outside))) == ["event:outside_workspace"]
    assert len(core.events) == 0


def test_queries_are_answered_from_the_books(core: AgentCore) -> None:
    core.feed(put_event(event("e1")))
    core.feed(put_event(event("e2")))
    core.feed(put_command(command()))
    effects = core.feed(Received(keys.events_query(SWARM), b"", 1.0, "query"))
    assert [e.key for e in effects if isinstance(e, Reply)] == [
        keys.event_key(SWARM, "e1"),
        keys.event_key(SWARM, "e2"),
    ]
    assert all(isinstance(e, Reply) for e in effects)
    replies = core.feed(Received(keys.commands_query(SWARM), b"", 1.0, "query"))
    assert len(replies) == 1 and isinstance(replies[0], Reply)
    assert codec.decode(replies[0].payload) == command()


def test_control_requests_for_us_hold_or_resume(core: AgentCore) -> None:
    key = keys.control_key(SWARM, ME)
    hold = ControlRequest(agent=ME, operator="op1", time=1.0, action="hold")
    effects = core.feed(Received(key, codec.encode(hold), 1.0, "query"))
    assert kinds(effects) == ["Log", "Control", "Reply"]
    assert effects[1] == Control("hold", "op1")
    other = ControlRequest(agent="a9", operator="op1", time=1.0, action="resume")
    effects = core.feed(Received(key, codec.encode(other), 1.0, "query"))
    assert reasons(effects) == ["ctl:agent_mismatch"]
    assert isinstance(effects[1], Reply) and effects[1].payload.startswith(b"error:")
    effects = core.feed(Received(key, b"", 1.0, "query"))
    assert reasons(effects) == ["ctl:empty"]


def test_a_tick_drives_first_and_publishes_at_the_configured_rates(core: AgentCore) -> None:
    ck_published = 0
    for n in range(21):
        effects = core.feed(tick(n * 0.1))
        assert isinstance(effects[0], Drive)
        assert not reasons(effects)
        ck_published += sum(
            isinstance(e, Publish) and isinstance(e.message, CkUpdate) for e in effects
        )
        states = [e for e in effects if isinstance(e, Publish) and e.key.endswith("/state")]
        assert len(states) == 1  # 10 Hz state at a 10 Hz loop
    assert ck_published == 5  # 2 Hz over 2 s, the first at t = 0


def test_a_peer_counts_while_fresh_and_stops_at_once_when_its_token_goes(
    core: AgentCore,
) -> None:
    # No token needed: after a heal, data was measured to come back before tokens do.
    assert core.feed(put_ck(ck("a2", seq=0))) == []
    core.feed(tick(0.1))
    assert core.state is not None and core.state.peers == ("a2",)
    assert kinds(core.feed(alive("a2", now=0.2))) == ["Log"]
    for n in range(2, 36):  # ticking on (a core that stalled blames no peer for it)
        core.feed(tick(n * 0.1))
    assert core.state is not None and core.state.peers == ()  # c_k older than 3 s
    core.feed(put_ck(ck("a2", seq=2), now=3.6))
    core.feed(tick(3.7))
    assert core.state is not None and core.state.peers == ("a2",)
    core.feed(alive("a2", now=3.75, up=False))
    core.feed(tick(3.8))
    assert core.state is not None and core.state.peers == ()  # at once, not after 3 s
    # c_k still in flight from before it left is refused; a restart counts again.
    assert reasons(core.feed(put_ck(ck("a2", seq=3), now=3.9))) == ["ck:just_left"]
    assert core.feed(put_ck(ck("a2", seq=0), now=4.5)) == []
    core.feed(tick(4.6))
    assert core.state is not None and core.state.peers == ("a2",)


def test_impostor_statistics_are_refused(core: AgentCore) -> None:
    assert reasons(core.feed(put_ck(ck("a2", value=1e3)))) == ["ck:coefficients_out_of_bounds"]
    assert reasons(core.feed(put_ck(ck("a2", weight=1e6)))) == ["ck:weight_out_of_bounds"]
    assert core.feed(put_ck(ck("a2", seq=5))) == []
    assert reasons(core.feed(put_ck(ck("a2", seq=5)))) == ["ck:stale_seq"]
    assert reasons(core.feed(put_ck(ck("a2", seq=10**12)))) == ["ck:seq_jump"]
    assert core.feed(put_ck(ck("a2", seq=6))) == []


def test_the_peer_table_is_bounded(core: AgentCore) -> None:
    rejected = 0
    for n in range(300):
        rejected += len(reasons(core.feed(alive(f"p{n}", now=0.0))))
    assert rejected == 300 - 256
    assert reasons(core.feed(alive("late", now=0.0))) == ["alive:table_full"]
    # A minute later the silent ones that left make room again.
    for n in range(10):
        core.feed(alive(f"p{n}", now=1.0, up=False))
    core.feed(tick(100.0, (10.0, 10.0)))
    core.feed(put_ck(ck("p100", seq=0), now=100.0))
    assert core.feed(alive("late", now=100.0)) != [] and not reasons(
        core.feed(alive("late", now=100.0))
    )


def test_a_flood_of_events_recomposes_phi_at_most_once_between_ticks(core: AgentCore) -> None:
    core.feed(tick(0.0))
    start = core.phi_revision
    relays = 0
    for n in range(200):
        item = put_event(event(f"dd{n}", kind="dd", position=(0.5, 0.5)), 0.01, via="reply")
        effects = core.feed(item)
        assert "Persist" in kinds(effects)
        relays += kinds(effects).count("Relay")
    assert core.phi_revision == start + 1  # the first acted on at once, the rest wait
    assert relays == 16  # re-announced up to the budget; digests carry the rest
    effects = core.feed(tick(0.1))
    assert core.phi_revision == start + 2 and len(core.events) == 200
    assert isinstance(effects[0], Drive) and not reasons(effects)


def test_between_ticks_phi_follows_each_event_a_spacing_apart(core: AgentCore) -> None:
    core.feed(tick(0.0))
    spacing = RECOMPOSE_SPACING * core.settings.dt
    start = core.phi_revision
    # Events a spacing apart are each acted on at once, without waiting for the tick.
    for n in range(3):
        effects = core.feed(put_event(event(f"ee{n}"), now=0.001 + n * spacing))
        assert "Publish" in kinds(effects)
        assert core.phi_revision == start + 1 + n
    # One a hair sooner waits: for the next change past the spacing, or the tick.
    late = 0.001 + 2 * spacing + 0.5 * spacing
    assert "Publish" not in kinds(core.feed(put_event(event("ee3"), now=late)))
    assert core.phi_revision == start + 3
    core.feed(put_event(event("ee4"), now=0.001 + 3 * spacing))
    assert core.phi_revision == start + 4 and len(core.events) == 5


def test_with_zones_in_force_phi_is_recomposed_once_between_ticks() -> None:
    # On the raster a recompose is O(events): the spacing does not apply.
    zone = ((0.2, 0.2), (0.4, 0.2), (0.4, 0.4), (0.2, 0.4))
    core = AgentCore(settings(no_go_zones=(zone,)))
    core.feed(tick(0.0))
    start = core.phi_revision
    for n in range(3):
        core.feed(put_event(event(f"ee{n}"), now=0.001 + n * core.settings.dt / 2))
    assert core.phi_revision == start + 1
    core.feed(tick(core.settings.dt))
    assert core.phi_revision == start + 2


def test_a_flood_spread_between_ticks_recomposes_phi_a_bounded_number_of_times(
    core: AgentCore,
) -> None:
    core.feed(tick(0.0))
    start = core.phi_revision
    for n in range(1000):  # one event every 0.1 ms, one tick period long
        core.feed(put_event(event(f"f{n}"), now=1e-4 * n, via="reply"))
    bound = 1 + math.ceil(1.0 / RECOMPOSE_SPACING)
    assert 1 < core.phi_revision - start <= bound


def test_liveliness_asks_for_a_fetch_after_the_debounce(core: AgentCore) -> None:
    core.feed(tick(0.0))
    core.feed(alive("a2", now=0.05))
    assert not [e for e in core.feed(tick(0.1)) if isinstance(e, Fetch)]
    fetches = [e for n in range(2, 8) for e in core.feed(tick(n * 0.1)) if isinstance(e, Fetch)]
    assert len(fetches) == 1


def test_periodic_fetch() -> None:
    core = AgentCore(settings(sync_period=1.0))
    fetched = [n for n in range(31) if any(isinstance(e, Fetch) for e in core.feed(tick(n * 0.1)))]
    assert fetched == [10, 20, 30]


def test_garbage_own_liveliness_and_foreign_keys(core: AgentCore) -> None:
    from swarmd.inputs import LinkChange

    assert core.feed(LinkChange("swarm/s1/alive/a1", True, 0.0)) == []  # our own token
    assert reasons(core.feed(LinkChange("swarm/s1/event/x", True, 0.0))) == ["alive:key"]
    assert reasons(core.feed(LinkChange("junk", True, 0.0))) == ["alive:key"]


def test_an_internal_failure_costs_one_input_and_stops_the_vehicle(core: AgentCore) -> None:
    def broken(*args: object, **kwargs: object) -> object:
        raise RuntimeError("boom")

    core.tick = broken  # type: ignore[method-assign, assignment]
    effects = core.feed(tick(0.0))
    assert reasons(effects) == ["internal:RuntimeError"]
    assert isinstance(effects[1], Drive) and effects[1].command.stop


def test_logs_name_what_happened(core: AgentCore) -> None:
    effects = core.feed(put_command(command()))
    logs = [e.message for e in effects if isinstance(e, Log)]
    assert logs and "c0" in logs[0] and "op1" in logs[0]
    assert math.isfinite(float(core.phik[0, 0]))


def test_a_peer_whose_books_differ_for_a_while_makes_us_fetch(core: AgentCore) -> None:
    core.feed(tick(0.0))
    assert core.state is not None
    theirs = core.state.model_copy(update={"agent": "a2", "digest": "f" * 16})
    key = keys.state_key(SWARM, "a2")
    core.feed(Received(key, codec.encode(theirs), 0.05))
    assert not [e for e in core.feed(tick(0.1)) if isinstance(e, Fetch)]  # not settled yet
    fetches = [e for n in range(2, 16) for e in core.feed(tick(n * 0.1)) if isinstance(e, Fetch)]
    assert len(fetches) == 1 and "a2" in fetches[0].reason
    # The same digest as ours asks for nothing.
    same = core.state.model_copy(update={"agent": "a2", "digest": core.digest()})
    core.feed(Received(key, codec.encode(same), 2.0))
    assert not [e for n in range(21, 40) for e in core.feed(tick(n * 0.1)) if isinstance(e, Fetch)]


def test_a_relayed_event_is_admitted_as_its_own(core: AgentCore) -> None:
    from swarmd.admission import relay_payload

    key = keys.event_key(SWARM, "ev1")
    relayed = Received(keys.relay_key(SWARM, "a2"), relay_payload(key, codec.encode(event())), 0.0)
    effects = core.feed(relayed)
    assert kinds(effects)[:2] == ["Persist", "Log"]  # a relayed copy is not relayed again
    assert core.feed(relayed) == []
    # Learned by a fetch, or from this robot itself: relayed on, unchanged.
    for via, name in (("reply", "ev9"), ("local", "ev8")):
        fresh = Received(keys.event_key(SWARM, name), codec.encode(event(name)), 0.0, via)  # type: ignore[arg-type]
        relay = core.feed(fresh)[1]
        assert isinstance(relay, Relay) and relay.key == keys.event_key(SWARM, name)
        assert relay.payload == codec.encode(event(name))
    bad = [
        Received(keys.relay_key(SWARM, "a2"), b"no separator", 0.0),
        Received(keys.relay_key(SWARM, "a2"), relay_payload("junk", b"x"), 0.0),
        Received(keys.relay_key(SWARM, "a2"), relay_payload(keys.ck_key(SWARM, "a3"), b""), 0.0),
        Received(keys.relay_key(SWARM, ME), relay_payload(key, codec.encode(event())), 0.0),
    ]
    assert [reasons(core.feed(b)) for b in bad] == [
        ["relay:framing"],
        ["relay:key"],
        ["relay:key"],
        ["own_agent_key"],
    ]


def test_a_signed_swarm_admits_by_signature_and_role_whoever_relays() -> None:
    import time as clock

    from protocol.models import ControlRequest
    from swarmd.admission import relay_payload
    from swarmd.security import generate_ca
    from swarmd.signing import Signer, issue_signing_certificate

    authority = generate_ca()

    def signer(name: str, kind: str) -> Signer:
        issued = issue_signing_certificate(authority, name, kind)  # type: ignore[arg-type]
        return Signer(issued.cert_pem, issued.key_pem)

    robot, operator = signer("a2", "robot"), signer("op1", "operator")
    core = AgentCore(settings(trust_anchor=authority.cert_pem.decode(), clock_offset=clock.time()))
    found = event(revision=0).model_copy(update={"origin": "a2"})
    signed = robot.sign(found)
    key = keys.event_key(SWARM, found.id)
    effects = core.feed(Received(key, signed, 0.0))
    assert "Persist" in kinds(effects)
    persisted = effects[0]
    assert isinstance(persisted, Persist) and persisted.wire == signed
    # Served to a late joiner and relayed exactly as signed.
    replies = core.feed(Received(keys.events_query(SWARM), b"", 0.1, "query"))
    assert [r.payload for r in replies if isinstance(r, Reply)] == [signed]

    plain = put_event(event("e2"))
    assert reasons(core.feed(plain)) == ["event:unsigned"]
    forged = robot.sign(command().model_copy(update={"operator": "a2"}))
    assert reasons(core.feed(Received(keys.command_key(SWARM, "a2"), forged, 0.2))) == [
        "cmd:wrong_role"
    ]
    real = operator.sign(command())
    relayed = Received(
        keys.relay_key(SWARM, "a3"), relay_payload(keys.command_key(SWARM, "op1"), real), 0.3
    )
    assert "Persist" in kinds(core.feed(relayed))  # a robot relays it; the operator signed it
    tampered = bytearray(real)
    tampered[-5] ^= 1
    assert reasons(core.feed(Received(keys.command_key(SWARM, "op1"), bytes(tampered), 0.4)))
    hold = ControlRequest(agent=ME, operator="a2", time=clock.time(), action="hold")
    control = Received(keys.control_key(SWARM, ME), robot.sign(hold), 0.5, "query")
    assert reasons(core.feed(control)) == ["ctl:wrong_role"]
    hold = ControlRequest(agent=ME, operator="op1", time=clock.time(), action="hold")
    control = Received(keys.control_key(SWARM, ME), operator.sign(hold), 0.6, "query")
    assert Control("hold", "op1") in core.feed(control)


def test_live_messages_outside_the_clock_window_are_counted_and_change_nothing(
    core: AgentCore,
) -> None:
    """c_k, state and control are judged against our wall clock (protocol.limits.check_time);
    events and commands may be old (a late joiner learns them) but not from the future."""
    from protocol import limits

    core.feed(tick(0.0))  # wall clock 1e6 from now on
    stale = ck("a2").model_copy(update={"time": 1_000_000.0 - limits.MAX_LIVE_AGE_S - 5})
    future = ck("a2").model_copy(update={"time": 1_000_000.0 + limits.MAX_FUTURE_SKEW_S + 5})
    assert reasons(core.feed(put_ck(stale))) == ["ck:time_past"]
    assert reasons(core.feed(put_ck(future))) == ["ck:time_future"]
    assert len(core.peers) == 0
    assert reasons(core.feed(put_ck(ck("a2")))) == []
    ahead = event("late").model_copy(update={"time": 1_000_000.0 + 3600})
    assert reasons(core.feed(put_event(ahead))) == ["event:time_future"]
    assert core.events.get("late") is None
    assert reasons(core.feed(put_event(event("old")))) == []  # stamped 100 s: old is fine
    hold = ControlRequest(agent=ME, operator="op1", time=1.0, action="hold")
    effects = core.feed(Received(keys.control_key(SWARM, ME), codec.encode(hold), 1.0, "query"))
    assert reasons(effects) == ["ctl:time_past"]
    assert not any(isinstance(e, Control) for e in effects)


def test_a_late_tick_credits_the_peers_plan_for_the_slots_it_skipped() -> None:
    """A starved shell that skips slots sees the same swarm statistics as one on time: the
    peer's predicted samples are credited per slot of dt on the clock, not per tick run."""
    plan = tuple(v for i in range(12) for v in (i * 2000, i * 1000))
    message = ck("a2", weight=1.0, value=0.1).model_copy(update={"plan": plan, "plan_dt": 0.1})
    message = CkUpdate.model_validate(message.model_dump())
    weights = []
    for times in ([0.0, 0.1, 0.2, 0.3, 0.4, 0.5], [0.0, 0.1, 0.5]):
        core = AgentCore(settings())
        core.feed(tick(times[0]))
        core.feed(put_ck(message, times[0] + 0.05))
        for now in times[1:]:
            core.feed(tick(now))
        weights.append(core.swarm_sum.weight)
    assert weights[0] == weights[1], weights
    # Five slots of 0.1 s credited (the memory decays the sum a little).
    assert math.isclose(weights[0], 1.0 + 5 * 0.1, rel_tol=1e-2), weights
