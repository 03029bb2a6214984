"""Real daemons on loopback for `swarmctl bench hostile` (and its tests), and what they say.

A `HostileFleet` is `count` `swarmd` processes of one unsigned swarm on plain TCP loopback
(a `tools.bench.fleet.LoopbackFleet`), each dialling the others. `Watch` follows their states
from an observer session (`tools.ops.observe`): how often each publishes, how its loop
ticks, what it counts as rejected. `exit_times` sends SIGTERM to all at once and times each exit.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from protocol.models import AgentState
from tools.bench.fleet import LoopbackFleet
from tools.errors import UserError
from tools.ops.observe import SwarmObserver

SWARM = "hostile"
RATE_HZ = 10.0
STATE_HZ = 10.0


class HostileFleet(LoopbackFleet):
    """`count` daemons of swarm `hostile` at 10 Hz, each dialling all others (with gossip);
    `extra`: more config tables, merged into every daemon's config (`merge_tables`)."""

    def __init__(
        self,
        root: Path,
        count: int = 2,
        sync_period_s: float = 2.0,
        extra: Mapping[str, Any] | None = None,
    ) -> None:
        tables = {
            "loop": {
                "rate_hz": RATE_HZ,
                "ck_publish_hz": 2.0,
                "state_publish_hz": STATE_HZ,
                "peer_timeout_s": 3.0,
                "sync_period_s": sync_period_s,
            },
            "dynamics": {"model": "single_integrator", "max_speed_mps": 2.0},
            "workspace": {"width_m": 20.0, "height_m": 20.0},
        }
        super().__init__(root, count, SWARM, tables, extra=extra)


@dataclass
class Window:
    """What the daemons' states showed over one stretch of time, per agent."""

    seconds: float = 0.0
    states: dict[str, int] = field(default_factory=dict)
    max_gap_s: dict[str, float] = field(default_factory=dict)
    ticks: dict[str, int] = field(default_factory=dict)
    overruns: dict[str, int] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)

    def state_hz(self) -> dict[str, float]:
        return {a: n / self.seconds for a, n in self.states.items()} if self.seconds else {}

    def tick_hz(self) -> dict[str, float]:
        return {a: n / self.seconds for a, n in self.ticks.items()} if self.seconds else {}


class Watch:
    """Follows every daemon's state; `window` measures a stretch of time while `during`
    runs (or sleeps)."""

    def __init__(self, fleet: LoopbackFleet) -> None:
        self.fleet = fleet
        self.observer = SwarmObserver(fleet.swarm, fleet.endpoints, ck=False)

    @property
    def states(self) -> dict[str, AgentState]:
        self.observer.drain()
        return self.observer.states

    def wait(
        self, condition: Callable[[dict[str, AgentState]], bool], timeout: float, what: str
    ) -> float:
        """Seconds until `condition(states)` held; UserError naming `what` past `timeout`."""
        start = time.monotonic()
        while time.monotonic() - start < timeout:
            if condition(self.states):
                return time.monotonic() - start
            self.fleet.check_running()
            time.sleep(0.05)
        detail = {a: (len(s.peers), s.events_known) for a, s in sorted(self.states.items())}
        raise UserError(
            f"timed out after {timeout:.0f} s waiting for {what} (peers, events): {detail}"
        )

    def wait_meshed(self, timeout: float = 90.0) -> float:
        """Seconds until every daemon of the fleet counts all the others (see `wait`)."""
        return self.wait(self.fleet.meshed, timeout, "the daemons to count each other")

    def window(self, during: Callable[[], None] | float) -> Window:
        """Run `during` (or sleep that many seconds) and measure the states meanwhile."""
        self.observer.drain()
        before = dict(self.observer.states)
        start = time.monotonic()
        result = Window()
        last: dict[str, float] = {}
        gaps: dict[str, float] = {}
        counts: dict[str, int] = {}

        def take() -> None:
            for item in self.observer.drain():
                if item.kind != "state":
                    continue
                at = item.wall_ns / 1e9
                if item.agent in last:
                    gaps[item.agent] = max(gaps.get(item.agent, 0.0), at - last[item.agent])
                last[item.agent] = at
                counts[item.agent] = counts.get(item.agent, 0) + 1

        first_wall = time.time()
        if callable(during):
            during_done = _in_thread(during)
            while not during_done():
                take()
                time.sleep(0.02)
        else:
            end = start + during
            while time.monotonic() < end:
                take()
                time.sleep(0.02)
        take()
        result.seconds = time.monotonic() - start
        end_wall = time.time()
        for agent in self.fleet.daemons:
            # A gap still open at the end counts too (a daemon that stopped publishing).
            tail = end_wall - last.get(agent, first_wall)
            result.max_gap_s[agent] = max(gaps.get(agent, 0.0), tail)
            result.states[agent] = counts.get(agent, 0)
            now_state, then = self.observer.states.get(agent), before.get(agent)
            if now_state is not None and then is not None:
                result.ticks[agent] = now_state.loop.ticks - then.loop.ticks
                result.overruns[agent] = now_state.loop.overruns - then.loop.overruns
                result.rejected[agent] = now_state.loop.rejected - then.loop.rejected
        return result

    def close(self) -> None:
        self.observer.close()


def _in_thread(work: Callable[[], None]) -> Callable[[], bool]:
    """Start `work` on a thread; the returned function tells whether it finished (and
    re-raises its error once it did)."""
    import threading

    errors: list[BaseException] = []

    def run() -> None:
        try:
            work()
        except BaseException as err:  # handed to the caller's thread
            errors.append(err)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()

    def done() -> bool:
        if thread.is_alive():
            return False
        if errors:
            raise errors[0]
        return True

    return done


def hears_everyone(session: Any, fleet: LoopbackFleet, timeout: float = 60.0) -> None:
    """Wait until `session` hears a state from every daemon: its links are up and the
    daemons' subscriptions known, so what it puts next reaches them (a put from a session
    that is still connecting goes nowhere)."""
    import zenoh

    from protocol import keys

    heard: set[str] = set()
    subscriber = session.declare_subscriber(
        keys.all_state(fleet.swarm), zenoh.handlers.RingChannel(256)
    )
    try:
        start = time.monotonic()
        while heard != set(fleet.daemons):
            if time.monotonic() - start > timeout:
                raise UserError(f"a session heard only {sorted(heard)} within {timeout:.0f} s")
            sample = subscriber.try_recv()
            if sample is None:
                time.sleep(0.05)
                continue
            heard.add(str(sample.key_expr).split("/")[3])
    finally:
        subscriber.undeclare()
    time.sleep(0.5)  # and our own declarations have reached them


def machine_load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"
