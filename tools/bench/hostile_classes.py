"""The hostile-input classes of `swarmctl bench hostile` besides the flood, on plain TCP.

- poison: events past every bound (a variance of 1e-40, weights of 1e308, times and
  revisions past their windows), a valid pair of EEs of which the operator then clears one
  (the clear that used to be fatal), and a hostile queryable that answers every resync with
  poison; then a daemon restarts (it used to crash-loop on what it had fetched).
- impostor: c_k under another agent's id (absurd weight and coefficients, a sequence jump),
  c_k and state on the receiver's own keys, and a fake liveliness token.

Each reports inputs sent, the loop's tick rate meanwhile, counted rejections (from the
daemons' states), what a correct swarm would hold that a daemon's store does not (lost),
and whether every daemon is alive.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import msgpack
import zenoh

from protocol import codec, keys
from protocol.models import CkUpdate, Event
from swarmd.bus import close_session
from tools.bench.hostile_fleet import SWARM, HostileFleet, Watch, hears_everyone, machine_load
from tools.ops.observe import observer_zenoh_config
from tools.zenoh_session import open_zenoh


def _session(endpoints: list[str]) -> zenoh.Session:
    return open_zenoh(observer_zenoh_config(endpoints))


def _event(event_id: str, revision: int = 0, status: str = "active", **extra: Any) -> Event:
    return Event(
        id=event_id,
        kind="ee",
        status=status,  # type: ignore[arg-type]
        position=extra.pop("position", (0.5, 0.5)),
        origin="op1",
        time=time.time(),
        revision=revision,
        **extra,
    )


def _bent(event: Event, **fields: Any) -> bytes:
    """`event`'s wire bytes with fields set past what the model admits (msgpack by hand)."""
    data = msgpack.unpackb(codec.encode(event), raw=False)
    data["b"].update(fields)
    return bytes(msgpack.packb(data))


def poison_inputs() -> list[tuple[str, bytes]]:
    """(key, payload) of events no daemon may take."""
    base = _event("poison")
    key = keys.event_key(SWARM, "poison")
    return [
        (key, _bent(base, sigma=[1e-40, 1e-40])),
        (key, _bent(base, weight=1e308)),
        (key, _bent(base, weight=-1.0)),
        (key, _bent(base, position=[float("nan"), 0.5])),
        (key, _bent(base, time=1e300)),
        (key, _bent(base, revision=2**63)),
        (key, codec.encode(base.model_copy(update={"time": time.time() + 3600}))),
        (key, b"\xff\x00garbage"),
    ]


def run_poison(fleet: HostileFleet, say: Callable[[str], None]) -> dict[str, Any]:
    fleet.start()
    watch = Watch(fleet)
    raw = _session(fleet.endpoints)
    queryable = None
    try:
        watch.wait_meshed()
        poison = poison_inputs()
        # A valid pair, each at a bound: the tiniest variance at a corner, the largest weight.
        tiny = _event("pair-a", sigma=(1e-6, 1e-6), position=(0.0, 0.0), weight=1e3)
        wide = _event("pair-b", sigma=(1.0, 1.0), weight=1e-3)
        cleared = _event("pair-a", revision=1, status="cleared", position=(0.0, 0.0))
        valid = [tiny, wide, cleared]
        answered: list[int] = []

        def answer(query: zenoh.Query) -> None:
            answered.append(1)
            for key, payload in poison:
                try:
                    query.reply(key, payload)
                except Exception:
                    return

        queryable = raw.declare_queryable(keys.events_query(SWARM), answer)
        hears_everyone(raw, fleet)

        def send() -> None:
            for key, payload in poison:
                raw.put(key, payload)
            for event in valid:
                raw.put(keys.event_key(SWARM, event.id), codec.encode(event))
                time.sleep(0.3)
            time.sleep(6.0)  # three resyncs (sync_period_s 2) answered with poison

        during = watch.window(send)
        watch.wait(
            lambda s: len(s) == fleet.count and all(x.events_known == 2 for x in s.values()),
            60.0,
            "every daemon to hold the valid pair",
        )
        # A restart: the daemon reloads its store and resyncs against the poisoned answer.
        restarted = "r00"
        daemon = fleet.daemons[restarted]
        ticks_before = watch.states[restarted].loop.ticks
        daemon.terminate()
        daemon.start()
        watch.wait(
            lambda s: restarted in s and 30 < s[restarted].loop.ticks < ticks_before,
            90.0,
            f"{restarted} to run again after its restart",
        )
        time.sleep(5.0)  # two more resyncs answered with poison
        alive = fleet.alive()
        rejected = {a: s.loop.rejected for a, s in watch.states.items()}
    finally:
        if queryable is not None:
            queryable.undeclare()
        fleet.stop()
        watch.close()
        close_session(raw)
    expected = {"pair-a", "pair-b"}
    lost = {a: len(expected - fleet.stored_events(a)) for a in fleet.daemons}
    wrong = {a: sorted(fleet.stored_events(a) - expected) for a in fleet.daemons}
    say(f"poison: resync queries answered with poison: {len(answered)}")
    return {
        "inputs": len(poison) + len(valid) + len(answered) * len(poison),
        "tick_hz": during.tick_hz(),
        "rejected": rejected,
        "lost": lost,
        "stored_wrongly": wrong,
        "alive": alive,
        "load": machine_load(),
    }


def run_impostor(fleet: HostileFleet, say: Callable[[str], None]) -> dict[str, Any]:
    fleet.start()
    watch = Watch(fleet)
    raw = _session(fleet.endpoints)
    token = None
    try:
        watch.wait_meshed()
        hears_everyone(raw, fleet)
        victim = "r01"
        k = 10
        now = time.time()

        def ck(seq: int, weight: float, value: float, agent: str = victim) -> bytes:
            # Built valid, then bent past the model's bounds where asked (msgpack by hand).
            valid = CkUpdate(
                agent=victim, seq=1, time=now, weight=1.0, k=k, coefficients=(0.0,) * (k * k)
            )
            data = msgpack.unpackb(codec.encode(valid), raw=False)
            data["b"].update(agent=agent, seq=seq, weight=weight, coefficients=[value] * (k * k))
            return bytes(msgpack.packb(data))

        inputs = [
            (keys.ck_key(SWARM, victim), ck(10**15, 1e6, 1e30)),  # absurd weight, coefficients
            (keys.ck_key(SWARM, victim), ck(10**15, 1.0, 0.0)),  # a plausible body, a seq jump
            (keys.ck_key(SWARM, victim), ck(10**15 + 1, 1e7, 1.0)),
            (keys.ck_key(SWARM, "r00"), ck(1, 1.0, 0.0, "r00")),  # on the receiver's own key
        ]
        for i in range(300):  # new ids: the peer table stays bounded
            inputs.append((keys.ck_key(SWARM, f"ghost{i:03d}"), ck(1, 1e6, 0.0, f"ghost{i:03d}")))

        def send() -> None:
            nonlocal token
            token = raw.liveliness().declare_token(keys.alive_key(SWARM, "phantom"))
            for key, payload in inputs:
                raw.put(key, payload)
            time.sleep(5.0)

        during = watch.window(send)
        states = watch.states
        counted = {a: list(s.peers) for a, s in states.items()}
        metric = {a: s.metric for a, s in states.items()}
        alive = fleet.alive()
        rejected = {a: during.rejected.get(a, 0) for a in fleet.daemons}
    finally:
        if token is not None:
            token.undeclare()
        fleet.stop()
        watch.close()
        close_session(raw)
    real_counted = all(victim in peers for a, peers in counted.items() if a != victim)
    phantom = any(
        "phantom" in peers or any(p.startswith("ghost") for p in peers)
        for peers in counted.values()
    )
    say(
        f"impostor: the real {victim} still counted: {real_counted}; a fake peer counted: {phantom}"
    )
    return {
        "inputs": len(inputs) + 1,
        "tick_hz": during.tick_hz(),
        "rejected": rejected,
        "real_agent_counted": real_counted,
        "fake_peer_counted": phantom,
        "metric": metric,
        "lost": 0,
        "alive": alive,
        "load": machine_load(),
    }
