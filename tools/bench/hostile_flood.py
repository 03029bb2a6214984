"""The valid flood of `swarmctl bench hostile`: many distinct, valid DD events, fast.

A flooding origin ("flood", like a robot whose perception went wild) puts `events`
distinct valid DD events on their own keys within `seconds`, and answers the swarm's
anti-entropy query with every event it put, as a robot serves what it stored. The daemons
rate-limit what it pushes (`swarmd.rate_limits`) and fetch the rest. Measured: each
daemon's state rate and loop tick rate during the flood, counted rejections, how long
until every daemon stored every event, what is missing from a daemon's store on disk once
stopped (lost; must be 0), and, under a second flood, how long each daemon takes to exit
on SIGTERM.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from protocol import codec, keys
from protocol.models import Event
from swarmd.bus import close_session
from swarmd.gossip import ANSWER_LIMIT
from tools.bench.hostile_fleet import (
    SWARM,
    HostileFleet,
    Watch,
    Window,
    hears_everyone,
    machine_load,
)
from tools.ops.observe import observer_zenoh_config
from tools.zenoh_session import open_zenoh

ORIGIN = "flood"
_GOLDEN = (5**0.5 - 1) / 2


def flood_events(count: int, prefix: str) -> list[tuple[str, bytes]]:
    """`count` distinct valid DD events (key, payload), spread over the workspace."""
    now = time.time()
    side = max(1, int(count**0.5) + 1)
    out = []
    for i in range(count):
        x = 0.02 + 0.96 * (i % side) / side
        y = 0.02 + 0.96 * (i // side) / side
        event = Event(
            id=f"{prefix}{i:06d}",
            kind="dd",
            status="active",
            position=(x, y),
            origin=ORIGIN,
            time=now,
            revision=0,
        )
        out.append((keys.event_key(SWARM, event.id), codec.encode(event)))
    return out


class Flooder:
    """A Zenoh peer in this process that puts events and serves every one it put."""

    def __init__(self, endpoints: list[str]) -> None:
        config = observer_zenoh_config(endpoints)
        self.session = open_zenoh(config)
        self._lock = threading.Lock()
        self._served: list[tuple[str, bytes]] = []
        self._answers = 0
        self.queries = 0
        self._queryable = self.session.declare_queryable(keys.events_query(SWARM), self._answer)

    def _answer(self, query: zenoh.Query) -> None:
        # As a robot answers (`swarmd.gossip.Gossip._answer`): at most ANSWER_LIMIT, from a
        # place that moves on by a golden-ratio stride with every answer.
        with self._lock:
            served = list(self._served)
            self._answers += 1
            answers = self._answers
        self.queries += 1
        window = served
        if len(served) > ANSWER_LIMIT:
            start = int((answers * _GOLDEN) % 1.0 * len(served))
            window = served[start : start + ANSWER_LIMIT]
            window += served[: ANSWER_LIMIT - len(window)]
        for key, payload in window:
            try:
                query.reply(key, payload)
            except Exception:  # the querier went away
                return

    def put(self, items: list[tuple[str, bytes]], seconds: float, stop: threading.Event) -> float:
        """Put `items` evenly over `seconds` (as fast as possible if it cannot keep up);
        they are served from the first put. Returns the seconds it took."""
        with self._lock:
            self._served.extend(items)
        start = time.monotonic()
        batch = max(1, len(items) // max(1, int(seconds * 100)))
        for index in range(0, len(items), batch):
            if stop.is_set():
                break
            for key, payload in items[index : index + batch]:
                self.session.put(key, payload)
            due = start + seconds * (index + batch) / len(items)
            pause = due - time.monotonic()
            if pause > 0:
                time.sleep(pause)
        return time.monotonic() - start

    def close(self) -> None:
        self._queryable.undeclare()
        close_session(self.session)


@dataclass
class FloodReport:
    daemons: int
    events: int
    send_s: float
    during: Window
    converge_s: float | None
    stored: dict[str, int]
    lost: dict[str, int]
    alive_after_flood: dict[str, bool]
    sigterm_s: dict[str, float | None]
    sigterm_flood_events: int
    counts: dict[str, dict[str, int]]
    load_before: str
    load_after: str

    def as_dict(self) -> dict[str, Any]:
        return {
            "daemons": self.daemons,
            "events": self.events,
            "send_s": self.send_s,
            "state_hz": self.during.state_hz(),
            "tick_hz": self.during.tick_hz(),
            "max_state_gap_s": self.during.max_gap_s,
            "overruns": self.during.overruns,
            "rejected_during": self.during.rejected,
            "converge_s": self.converge_s,
            "stored": self.stored,
            "lost": self.lost,
            "alive_after_flood": self.alive_after_flood,
            "sigterm_s": self.sigterm_s,
            "sigterm_flood_events": self.sigterm_flood_events,
            "counts": self.counts,
            "load_before": self.load_before,
            "load_after": self.load_after,
        }


def run_flood(
    fleet: HostileFleet,
    events: int,
    seconds: float,
    converge_timeout: float,
    say: Callable[[str], None] = lambda _: None,
) -> FloodReport:
    """Start `fleet`, flood it, wait for every daemon to store every event, then SIGTERM it
    under a second flood. The fleet is stopped on return."""
    flood = flood_events(events, "fl")
    tail = flood_events(max(1000, events // 5), "ft")
    load_before = machine_load()
    fleet.start()
    watch = Watch(fleet)
    flooder = Flooder(fleet.endpoints)
    stop = threading.Event()
    try:
        watch.wait_meshed()
        hears_everyone(flooder.session, fleet)
        say(f"flood: {events} distinct DD events in {seconds:g} s into {fleet.count} daemons")
        sent: list[float] = []
        during = watch.window(lambda: sent.append(flooder.put(flood, seconds, stop)))
        alive = fleet.alive()
        say(
            f"flood: sent in {sent[0]:.2f} s; states/s "
            + ", ".join(f"{a} {v:.1f}" for a, v in sorted(during.state_hz().items()))
        )
        converge: float | None
        try:
            converge = sent[0] + watch.wait(
                lambda s: (
                    len(s) == fleet.count and all(x.events_known >= events for x in s.values())
                ),
                converge_timeout,
                f"every daemon to hold all {events} events",
            )
        except Exception as err:  # reported as not converged, with what the stores hold
            say(f"flood: {err}")
            converge = None
        say(f"flood: all stored everywhere after {converge} s; SIGTERM under a second flood")
        tail_done = threading.Event()

        def second_flood() -> None:
            flooder.put(tail, 2.0, stop)
            tail_done.set()

        thread = threading.Thread(target=second_flood, daemon=True)
        thread.start()
        time.sleep(1.0)  # well into the second flood
        sigterm = fleet.exit_times()
        stop.set()
        thread.join(10.0)
    finally:
        stop.set()
        fleet.stop()
        watch.close()
        flooder.close()
    wanted = {event_id for event_id in (codec.decode(p, Event).id for _, p in flood)}
    stored = {a: fleet.stored_events(a) for a in fleet.daemons}
    return FloodReport(
        daemons=fleet.count,
        events=events,
        send_s=sent[0],
        during=during,
        converge_s=converge,
        stored={a: len(ids & wanted) for a, ids in stored.items()},
        lost={a: len(wanted - ids) for a, ids in stored.items()},
        alive_after_flood=alive,
        sigterm_s=sigterm,
        sigterm_flood_events=len(tail),
        counts={a: fleet.log_counts(a) for a in fleet.daemons},
        load_before=load_before,
        load_after=machine_load(),
    )
