"""No-go zones through one `AgentCore`, h11 style: inputs in, effects out, state checked."""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Sequence

import numpy as np
import pytest
from core_inputs import ME, SWARM, event, put_event, settings, tick

from agents.nogo import zone_mass
from agents.planner_geometry import disc_gaps
from protocol import codec, keys
from protocol.models import Event, Zone
from swarmd.admission import relay_payload
from swarmd.books import books_digest
from swarmd.core import AgentCore
from swarmd.effects import Persist, Rejected, Relay, Reply
from swarmd.inputs import Received
from swarmd.security import generate_ca
from swarmd.signing import Signer, issue_signing_certificate
from swarmd.zones import MAX_DD_KEEP_OUTS, dd_keep_outs, keep_out_radius

SQUARE = ((0.3, 0.3), (0.6, 0.3), (0.6, 0.6), (0.3, 0.6))


def zone(
    zone_id: str = "pond",
    revision: int = 0,
    status: str = "active",
    polygon: tuple[tuple[float, float], ...] = SQUARE,
    operator: str = "op1",
    time: float = 300.0,
) -> Zone:
    return Zone(
        id=zone_id,
        polygon=polygon,
        status=status,  # type: ignore[arg-type]
        operator=operator,
        time=time + revision,
        revision=revision,
    )


def put_zone(
    message: Zone, now: float = 0.0, via: str = "put", wire: bytes | None = None
) -> Received:
    payload = codec.encode(message) if wire is None else wire
    return Received(keys.zone_key(SWARM, message.id), payload, now, via)  # type: ignore[arg-type]


def kinds(effects: Sequence[object]) -> list[str]:
    return [type(e).__name__ for e in effects]


def reasons(effects: Sequence[object]) -> list[str]:
    return [e.reason for e in effects if isinstance(e, Rejected)]


def mass_in(core: AgentCore, polygon: tuple[tuple[float, float], ...]) -> float:
    return zone_mass(core.basis.reconstruct(core.phik, 100), core.basis, [polygon])


def test_a_zone_is_persisted_and_the_target_empties_inside_it(core: AgentCore) -> None:
    core.feed(tick(0.0))
    before = mass_in(core, SQUARE)
    revision = core.phi_revision
    effects = core.feed(put_zone(zone(), now=0.05))
    assert kinds(effects) == ["Persist", "Log", "Publish"]
    assert isinstance(effects[0], Persist) and effects[0].record == zone()
    assert core.phi_revision == revision + 1 and core.zones_revision == 1
    assert [p.tolist() for p in core.no_go_zones()] == [[list(v) for v in SQUARE]]
    after = mass_in(core, SQUARE)
    assert before > 0.08 and after < 0.2 * before
    assert core.feed(put_zone(zone(), now=0.06)) == []  # a duplicate asks for nothing


def test_a_clear_supersedes_and_an_older_activation_stays_out(core: AgentCore) -> None:
    core.feed(tick(0.0))
    core.feed(put_zone(zone(revision=1)))
    core.feed(tick(0.1))
    effects = core.feed(put_zone(zone(revision=2, status="cleared"), now=0.15))
    assert kinds(effects)[:2] == ["Persist", "Log"]
    assert core.no_go_zones() == () and core.zones.active() == []
    assert mass_in(core, SQUARE) > 0.08
    late = core.feed(put_zone(zone(revision=1), now=0.2))
    assert reasons(late) == ["zone:old_revision"] and core.no_go_zones() == ()
    # A clear of a zone never seen is kept (so a late activation loses) but changes no phi.
    revision = core.phi_revision
    kept = core.feed(put_zone(zone("other", revision=3, status="cleared"), now=0.3))
    assert kinds(kept) == ["Persist", "Log"] and core.phi_revision == revision
    assert core.zones.get("other") is not None


def test_config_zones_come_first_and_stay(core: AgentCore) -> None:
    config_zone = ((0.65, 0.65), (0.95, 0.65), (0.8, 0.95))  # area 0.045
    core = AgentCore(settings(no_go_zones=(config_zone,)))
    core.feed(tick(0.0))
    assert mass_in(core, config_zone) < 0.25 * 0.045
    core.feed(put_zone(zone()))
    polygons = core.no_go_zones()
    assert len(polygons) == 2 and np.array_equal(polygons[0], np.array(config_zone))
    assert all(p.dtype == np.float64 and p.shape[1] == 2 for p in polygons)


def test_bad_zones_get_one_specific_rejection_and_change_nothing(core: AgentCore) -> None:
    core.feed(tick(0.0))
    phik, digest = core.phik.copy(), core.digest()
    good = codec.encode(zone())
    cases = {
        put_zone(zone(), wire=b"\xff\x00junk"): "zone:msgpack",
        Received("swarm/s1/zone/other", good, 0.0, "put"): "zone:id_mismatch",
        Received("swarm/s1/zone/a*b", good, 0.0, "put"): "zone:key",
        Received("swarm/s1/zone/pond", codec.encode(event()), 0.0, "put"): "zone:type",
    }
    for item, reason in cases.items():
        effects = core.feed(item)
        assert reasons(effects) == [reason], item.key
        assert len(effects) == 1
    assert (core.phik == phik).all() and core.digest() == digest and len(core.zones) == 0


def test_a_zone_outside_a_narrow_workspace_is_rejected() -> None:
    from swarmd.workspace import Workspace

    core = AgentCore(settings(workspace=Workspace(20.0, 10.0)))  # 1 x 0.5 units
    effects = core.feed(put_zone(zone(polygon=((0.1, 0.1), (0.4, 0.1), (0.3, 0.53)))))
    assert reasons(effects) == ["zone:outside_workspace"] and len(core.zones) == 0


def test_zones_past_the_budget_are_rejected_and_counted(core: AgentCore) -> None:
    from swarmd.zones import MAX_ACTIVE_ZONE_VERTICES, MAX_ACTIVE_ZONES

    core.feed(tick(0.0))

    def small(i: int) -> Zone:
        x, y = 0.02 + 0.03 * (i % 30), 0.02 + 0.3 * (i // 30)
        return zone(f"z{i}", polygon=((x, y), (x + 0.02, y), (x + 0.02, y + 0.02)))

    for i in range(MAX_ACTIVE_ZONES):
        assert reasons(core.feed(put_zone(small(i), now=0.01 * i, via="reply"))) == []
    effects = core.feed(put_zone(small(MAX_ACTIVE_ZONES), now=1.0, via="reply"))
    assert reasons(effects) == ["zone:too_many"] and len(core.zones) == MAX_ACTIVE_ZONES
    assert len(core.no_go_zones()) == MAX_ACTIVE_ZONES
    # A clear always fits, and frees the room for another.
    cleared = zone("z0", revision=1, status="cleared", polygon=small(0).polygon)
    assert reasons(core.feed(put_zone(cleared, now=1.1, via="reply"))) == []
    assert reasons(core.feed(put_zone(small(MAX_ACTIVE_ZONES), now=1.2, via="reply"))) == []
    assert len(core.no_go_zones()) == MAX_ACTIVE_ZONES
    # Vertices count too: a few zones of 64 vertices each reach the vertex budget first.
    fresh = AgentCore(settings())
    fresh.feed(tick(0.0))
    ring = [
        (0.5 + 0.1 * np.cos(a), 0.5 + 0.1 * np.sin(a))
        for a in np.linspace(0.0, 2.0 * np.pi, 64, endpoint=False)
    ]
    taken = 0
    for i in range(MAX_ACTIVE_ZONE_VERTICES // 64 + 1):
        got = reasons(fresh.feed(put_zone(zone(f"r{i}", polygon=tuple(ring)), via="reply")))
        taken += got == []
        if got:
            assert got == ["zone:too_many"]
    assert taken == MAX_ACTIVE_ZONE_VERTICES // 64


def test_zones_are_in_the_digest_served_and_relayed(core: AgentCore) -> None:
    empty = core.digest()
    core.feed(put_event(event()))
    with_event = core.digest()
    core.feed(put_zone(zone()))
    assert core.digest() not in (empty, with_event)
    assert core.digest() == books_digest(core.events, core.commands, core.zones.all())
    # Served on the zone's own key, as the bytes it came in.
    answer = core.feed(Received(keys.zones_query(SWARM), b"", 0.1, "query"))
    assert answer == [Reply(keys.zone_key(SWARM, "pond"), codec.encode(zone()))]
    # Learned from a fetch: relayed once, unchanged.
    fetched = core.feed(put_zone(zone("z2", polygon=SQUARE), via="reply"))
    relays = [e for e in fetched if isinstance(e, Relay)]
    assert relays == [Relay(keys.zone_key(SWARM, "z2"), codec.encode(zone("z2")))]
    # And a peer's relay of a zone is admitted as the zone itself.
    other = AgentCore(settings(agent="a9"))
    payload = relay_payload(keys.zone_key(SWARM, "z3"), codec.encode(zone("z3")))
    taken = other.feed(Received(keys.relay_key(SWARM, "a2"), payload, 0.0, "put"))
    assert kinds(taken)[:2] == ["Persist", "Log"] and other.zones.get("z3") == zone("z3")


def test_replicas_that_saw_the_same_zones_in_any_order_agree() -> None:
    items = [zone(revision=0), zone(revision=2, status="cleared"), zone("b", revision=1)]
    first, second = AgentCore(settings()), AgentCore(settings(agent="a2"))
    for item in items:
        first.feed(put_zone(item))
    for item in reversed(items):
        second.feed(put_zone(item))
    assert first.digest() == second.digest()
    assert [z.id for z in first.zones.active()] == [z.id for z in second.zones.active()] == ["b"]


def test_only_an_operator_may_originate_a_zone() -> None:
    ca = generate_ca()
    now = dt.datetime.now(dt.UTC).timestamp()

    def signer(name: str, kind: str) -> Signer:
        issued = issue_signing_certificate(ca, name, kind)  # type: ignore[arg-type]
        return Signer(issued.cert_pem, issued.key_pem)

    core = AgentCore(settings(trust_anchor=ca.cert_pem.decode(), clock_offset=now))
    alice, robot = signer("alice", "operator"), signer("r2", "robot")
    mine = zone(operator="alice", time=now - 5)
    assert reasons(core.feed(put_zone(mine))) == ["zone:unsigned"]
    forged = zone(operator="r2", time=now - 5)
    assert reasons(core.feed(put_zone(forged, wire=robot.sign(forged)))) == ["zone:wrong_role"]
    impostor = alice.sign_bytes(codec.encode(zone(operator="bob", time=now - 5)))
    assert reasons(core.feed(put_zone(mine, wire=impostor))) == ["zone:origin_mismatch"]
    signed = alice.sign(mine)
    effects = core.feed(put_zone(mine, wire=signed))
    assert isinstance(effects[0], Persist) and effects[0].wire == signed
    assert core.zones.get("pond") == mine and ME == "a1"


def test_the_zone_polygons_are_rebuilt_only_when_the_active_zones_change(
    core: AgentCore,
) -> None:
    core.feed(tick(0.0))
    core.feed(put_zone(zone(), now=0.05))
    first = core.no_go_zones()
    assert core.no_go_zones() is first  # the planner asks every tick: the same arrays
    assert not first[0].flags.writeable  # shared, so nobody may change them
    other = ((0.7, 0.7), (0.9, 0.7), (0.8, 0.9))
    core.feed(put_zone(zone("rocks", polygon=other), now=0.1))
    assert [p.tolist() for p in core.no_go_zones()] == [
        [list(v) for v in SQUARE],
        [list(v) for v in other],
    ]
    core.feed(put_zone(zone(revision=1, status="cleared"), now=0.2))
    assert [p.tolist() for p in core.no_go_zones()] == [[list(v) for v in other]]


def test_an_active_dd_is_a_keep_out_for_the_planner_only(core: AgentCore) -> None:
    core.feed(tick(0.0))
    dd = event("dd1", kind="dd", position=(0.3, 0.6))  # sigma 0.01: 0.1 units each way
    core.feed(put_event(dd, now=0.05))
    core.feed(put_event(event("ee1", kind="ee", position=(0.7, 0.2)), now=0.06))
    assert core.no_go_zones() == ()  # neither the target's zones nor the fence
    (keep_out,) = core.planner_discs()  # the EE keeps nobody out
    assert keep_out.tolist() == pytest.approx([0.3, 0.6, 0.15])  # 1.5 standard deviations
    signed = disc_gaps(np.array([0.3 + 0.149, 0.6]), core.planner_discs())
    assert signed[0] < 0.0
    assert disc_gaps(np.array([0.3 + 0.16, 0.6]), core.planner_discs())[0] > 0.0
    with pytest.raises(ValueError):
        core.planner_discs()[0, 2] = 1.0  # shared between ticks: read-only
    core.feed(put_event(event("dd1", revision=1, kind="dd", status="cleared"), now=0.1))
    assert core.planner_discs().shape == (0, 3)


def test_a_keep_out_is_bounded_and_can_be_turned_off() -> None:
    wide = Event(
        id="dd1",
        kind="dd",
        status="active",
        position=(0.5, 0.5),
        sigma=(0.5, 0.01),
        origin="op1",
        time=100.0,
        revision=0,
    )
    # sqrt(0.5) * 1.5 = 1.06 units, held to a quarter of the shorter side.
    assert keep_out_radius(wide, 1.5, (1.0, 0.5)) == pytest.approx(0.125)
    assert keep_out_radius(wide, 0.0, (1.0, 1.0)) == 0.0
    assert dd_keep_outs([wide], 0.0, (1.0, 1.0)).shape == (0, 3)
    with pytest.raises(ValueError, match="sigmas"):
        keep_out_radius(wide, math.nan, (1.0, 1.0))
    off = AgentCore(settings(dd_keep_out_sigmas=0.0))
    off.feed(tick(0.0))
    off.feed(put_event(event("dd1", kind="dd"), now=0.05))
    assert off.planner_discs().shape == (0, 3)


def test_a_flood_of_dds_gives_the_planner_a_bounded_number_of_keep_outs() -> None:
    def dd(index: int, weight: float) -> Event:
        return Event(
            id=f"dd{index:04d}",
            kind="dd",
            status="active",
            position=(0.1 + 0.8 * (index % 50) / 50, 0.1 + 0.8 * (index // 50) / 60),
            origin="op1",
            weight=weight,
            time=100.0 + index,
            revision=0,
        )

    flood = [dd(i, 1.0) for i in range(3000)]
    heavy = dd(3000, 5.0)  # the oldest would lose on time; its weight keeps it
    heavy = heavy.model_copy(update={"time": 1.0})
    keep_outs = dd_keep_outs([*flood, heavy], 1.5, (1.0, 1.0))
    assert len(keep_outs) == MAX_DD_KEEP_OUTS
    centres = {tuple(np.round(disc[:2], 6)) for disc in keep_outs}
    assert tuple(np.round(heavy.position, 6)) in centres
    # Then the newest: dd2999 down to dd2969 (31 of them).
    newest = {tuple(np.round(e.position, 6)) for e in flood[-(MAX_DD_KEEP_OUTS - 1) :]}
    assert newest <= centres
    # A field's handful of DDs is untouched: every one, by id.
    few = dd_keep_outs(flood[:5], 1.5, (1.0, 1.0))
    assert [tuple(np.round(disc[:2], 6)) for disc in few] == [
        tuple(np.round(e.position, 6)) for e in flood[:5]
    ]


def test_a_dd_at_its_fields_bounds_keeps_a_bounded_disc_and_the_core_ticks_on() -> None:
    from protocol.limits import MAX_VARIANCE, MIN_VARIANCE

    core = AgentCore(settings())
    core.feed(tick(0.0))
    for index, (sigma, weight) in enumerate(
        [((MAX_VARIANCE, MAX_VARIANCE), 1e3), ((MIN_VARIANCE, MIN_VARIANCE), 1e-3)]
    ):
        dd = Event(
            id=f"dd{index}",
            kind="dd",
            status="active",
            position=(1e-300, 1.0),  # on the field's corner
            sigma=sigma,
            origin="op1",
            weight=weight,
            time=100.0,
            revision=0,
        )
        core.feed(put_event(dd, now=0.05 + index))
        # The same DD stamped far in the future is refused, and nothing stored changes.
        late = dd.model_copy(update={"id": f"late{index}", "time": 1e9})
        (refused,) = core.feed(put_event(late, now=0.06 + index))
        assert isinstance(refused, Rejected) and refused.reason == "event:time_future"
    discs = core.planner_discs()
    assert discs.shape == (2, 3) and np.all(np.isfinite(discs))
    assert discs[:, 2].min() > 0.0 and discs[:, 2].max() <= 0.25  # a quarter of the field
    for step in range(1, 20):
        effects = core.feed(tick(2.0 + 0.1 * step))
        assert not any(isinstance(e, Rejected) for e in effects), effects
    assert core.last_output is not None and np.all(np.isfinite(core.last_output.command.control))
