"""`swarmctl bench bus`, the black-hole phase: events while one peer is a black hole.

One daemon of the fleet is frozen with SIGSTOP: its kernel still holds its sockets, it
answers nothing, its leases run out at the others (a robot whose radio died mid-sentence, or
whose process hangs). Events then go to the others one at a time, timed until every live
daemon stores them and shows the new phi, as in the events phase. Nothing the live
daemons do may wait for the black hole: before `swarmd.zenoh_runtime`, closing its links
froze every link of the closing session for 10 s. At the end the daemon is thawed and the
time until it holds every event is measured (anti-entropy after the return).
"""

from __future__ import annotations

import os
import random
import signal
import time
from pathlib import Path
from typing import Any

from swarmd.store import read_records
from tools.bench.bus_fleet import SWARM, BenchFleet, summary, wait_ready
from tools.bench.bus_phases import publish_event
from tools.ops.observe import Received, SwarmObserver

LEASE_S = 1.0
"""The daemons' Zenoh lease (the config's default): a frozen peer is dropped after it."""
CATCH_UP_TIMEOUT_S = 30.0


def run_blackhole(
    root: Path, daemons: int, events: int, rate_hz: float, rng: random.Random
) -> dict[str, Any]:
    """Freeze one of `daemons`, time `events` events to the others, thaw it, time its catch-up.

    Returns per-event milliseconds until every live daemon stored the event and showed the
    new phi (p50/p99 via `summary`), and seconds until the thawed daemon held all events.
    """
    if daemons < 3:
        raise ValueError(f"the black-hole phase needs at least 3 daemons, got {daemons}")
    fleet = BenchFleet(root, daemons, rate_hz=rate_hz, state_publish_hz=rate_hz)
    period = 1.0 / rate_hz
    store_all: list[float] = []
    phi_all: list[float] = []
    missing = 0
    ids: list[str] = []
    fleet.start()
    victim = sorted(fleet.daemons)[-1]
    live = [a for a in sorted(fleet.daemons) if a != victim]
    thawed_at: float | None = None
    caught_up_s: float | None = None
    try:
        with SwarmObserver(SWARM, fleet.endpoints) as observer:

            def sink(items: list[Received]) -> None:
                del items

            ready_s = wait_ready(fleet, observer, sink=sink)
            pid = fleet.pids()[victim]
            os.kill(pid, signal.SIGSTOP)
            try:
                # Past the lease, every live daemon has dropped the frozen one (and closed
                # its links: the moment that used to stall the others).
                time.sleep(LEASE_S + 1.5)
                for index in range(events):
                    run = publish_event(
                        observer, fleet, live, f"blackhole-{index}", period, rng, sink
                    )
                    event_id, written, phi = run.event_id, run.written, run.phi
                    ids.append(event_id)
                    missing += 2 * len(live) - len(written) - len(phi)
                    if len(written) == len(live):
                        store_all.append(max(written.values()))
                    if len(phi) == len(live):
                        phi_all.append(max(phi.values()))
            finally:
                os.kill(pid, signal.SIGCONT)
                thawed_at = time.monotonic()
            wanted = {("event", event_id) for event_id in ids}
            deadline = thawed_at + CATCH_UP_TIMEOUT_S
            while time.monotonic() < deadline:
                if wanted <= set(read_records(fleet.data_dir(victim))):
                    caught_up_s = time.monotonic() - thawed_at
                    break
                observer.drain()
                time.sleep(0.05)
            fleet.check_running()
    finally:
        fleet.stop()
    return {
        "daemons": daemons,
        "black_hole": victim,
        "events": events,
        "ready_s": round(ready_s, 2),
        "missing": missing,
        "live_daemons_ms": {"store_write": summary(store_all), "phi_state": summary(phi_all)},
        "caught_up_after_thaw_s": None if caught_up_s is None else round(caught_up_s, 2),
    }
