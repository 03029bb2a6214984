"""`swarmctl bench bus`: the phases it plays (events one at a time, then a load window)."""

from __future__ import annotations

import os
import random
import re
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

import numpy as np

from protocol import codec, keys
from protocol.models import AgentState, Event
from swarmd.store import JournalTail
from tools.bench.bus_fleet import (
    CK_PUBLISH_HZ,
    EVENT_TIMEOUT_S,
    POLL_S,
    READY_TIMEOUT_S,
    SETTLE_S,
    SWARM,
    BenchFleet,
    CkLatency,
    Traffic,
    summary,
    wait_ready,
)
from tools.ops.observe import CpuMeter, Received, SwarmObserver, memory_bytes, tcp_bytes_sent

# -- phase 1 and 2: events ------------------------------------------------------------------


def run_events(
    root: Path, daemons: int, events: int, rate_hz: float, rng: random.Random
) -> dict[str, Any]:
    # Twice the loop rate: every tick publishes its state whatever the jitter of tick starts.
    state_hz = min(200.0, 2.0 * rate_hz)
    fleet = BenchFleet(root, daemons, rate_hz=rate_hz, state_publish_hz=state_hz)
    period = 1.0 / rate_hz
    write_all: list[float] = []
    visible_all: list[float] = []
    phi_all: list[float] = []
    write_each: list[float] = []
    visible_each: list[float] = []
    phi_each: list[float] = []
    missing = 0
    tracked: list[Tracked] = []
    fleet.start()
    try:
        with SwarmObserver(SWARM, fleet.endpoints) as observer:
            ck = CkLatency(observer)
            traffic = Traffic()

            def sink(items: list[Received]) -> None:
                ck(items)
                traffic(items)

            ready_s = wait_ready(fleet, observer, sink=ck)
            first = dict(observer.states)
            agents = sorted(fleet.daemons)
            t0 = time.monotonic()
            meter = CpuMeter(fleet.pids().values())
            for index in range(events):
                run = publish_event(
                    observer, fleet, agents, f"bench-{int(rate_hz)}hz-{index}", period, rng, sink
                )
                written, visible, phi = run.written, run.visible, run.phi
                tracked.append(
                    Tracked(
                        run.event_id,
                        run.t_pub,
                        {a: s.phi_revision for a, s in run.base.items()},
                        written,
                        phi,
                    )
                )
                missing += 3 * len(agents) - len(written) - len(visible) - len(phi)
                write_each.extend(written.values())
                visible_each.extend(visible.values())
                phi_each.extend(phi.values())
                if len(written) == len(agents):
                    write_all.append(max(written.values()))
                if len(visible) == len(agents):
                    visible_all.append(max(visible.values()))
                if len(phi) == len(agents):
                    phi_all.append(max(phi.values()))
                fleet.check_running()
            elapsed = time.monotonic() - t0
            cpu = meter.read()
            last = dict(observer.states)
    finally:
        fleet.stop()
    state_rates = [traffic.samples.get((a, "state"), 0) / elapsed for a in agents]
    ticks = sum(last[a].loop.ticks - first[a].loop.ticks for a in last)
    overruns = sum(last[a].loop.overruns - first[a].loop.overruns for a in last)
    return {
        "daemons": daemons,
        "rate_hz": rate_hz,
        "state_publish_hz": state_hz,
        "state_hz_measured_min": round(min(state_rates), 2),
        "tick_period_ms": round(1e3 * period, 3),
        "events": events,
        "ready_s": round(ready_s, 2),
        "missing": missing,
        "all_daemons_ms": {
            "store_write": summary(write_all),
            "store_on_disk": summary(visible_all),
            "phi_state": summary(phi_all),
        },
        # Per event, in publish order (events reaching every daemon only).
        "all_daemons_samples_ms": {
            "store_write": [round(v, 2) for v in write_all],
            "store_on_disk": [round(v, 2) for v in visible_all],
            "phi_state": [round(v, 2) for v in phi_all],
        },
        "per_daemon_ms": {
            "store_write": summary(write_each),
            "store_on_disk": summary(visible_each),
            "phi_state": summary(phi_each),
        },
        "tick_work_ms_p50": round(
            float(np.median([s.loop.last_tick_ms for s in last.values()])), 3
        ),
        "overrun_pct": round(100.0 * overruns / ticks, 3) if ticks else None,
        "ck_latency_ms": summary(ck.samples_ms),
        "host": host_summary(cpu),
        "breakdown_ms": breakdown(fleet, tracked),
    }


@dataclass(frozen=True)
class Tracked:
    """One event's measurements, kept for the breakdown from the daemons' logs."""

    event_id: str
    t_pub: int
    phi_before: dict[str, int]
    written: dict[str, float]
    phi: dict[str, float]


_LOG_LINE = re.compile(
    r"^(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3}) INFO swarmd: "
    r"(?:event (\S+) (?:new|updated):|phi revision (\d+)$)"
)


def _log_times(text: str) -> tuple[dict[str, float], dict[int, float]]:
    """Wall clock (ms since the epoch) of each "event <id> new" and "phi revision <n>" line.

    `logging` truncates to the millisecond, so half a millisecond is added back.
    """
    events: dict[str, float] = {}
    revisions: dict[int, float] = {}
    for line in text.splitlines():
        match = _LOG_LINE.match(line)
        if match is None:
            continue
        when = datetime.strptime(match.group(1), "%Y-%m-%d %H:%M:%S,%f").timestamp() * 1e3
        if match.group(2) is not None:
            events.setdefault(match.group(2), when + 0.5)
        else:
            revisions.setdefault(int(match.group(3)), when + 0.5)
    return events, revisions


def breakdown(fleet: BenchFleet, tracked: list[Tracked]) -> dict[str, Any] | None:
    """Where an event's time goes in each daemon, from the daemons' own log lines (1 ms
    resolution): waiting for the tick + wire (to the store write), persisting (fsync, rename,
    fsync of the folder), recomposing phi + the control step, and publishing the state."""
    stages: dict[str, list[float]] = {
        "tick_wait_and_wire": [],
        "persist": [],
        "recompose_and_control": [],
        "state_publish": [],
    }
    for agent, daemon in fleet.daemons.items():
        events, revisions = _log_times(daemon.log_text())
        for item in tracked:
            logged = events.get(item.event_id)
            recomposed = revisions.get(item.phi_before[agent] + 1)
            written, phi = item.written.get(agent), item.phi.get(agent)
            if logged is None or recomposed is None or written is None or phi is None:
                continue
            t_written = item.t_pub / 1e6 + written
            stages["tick_wait_and_wire"].append(written)
            stages["persist"].append(logged - t_written)
            stages["recompose_and_control"].append(recomposed - logged)
            stages["state_publish"].append(item.t_pub / 1e6 + phi - recomposed)
    if not stages["persist"]:
        return None  # e.g. logs without timestamps (under systemd)
    return {name: summary(values) for name, values in stages.items()}


def host_summary(cpu: dict[str, Any]) -> dict[str, float]:
    """What the machine did over a phase, in % of one core (see tools.ops.observe.CpuMeter)."""
    return {
        "fleet_cpu_pct": round(cpu["fleet"], 1),
        "bench_cpu_pct": round(cpu["bench"], 1),
        "other_cpu_pct": round(cpu["other"], 1),
        "host_cpu_pct": round(cpu["host"], 1),
        "loadavg_1m_start": round(cpu["loadavg_1m_start"], 2),
        "loadavg_1m_end": round(cpu["loadavg_1m_end"], 2),
    }


@dataclass(frozen=True)
class EventRun:
    """One published event: when, the states before it, and per daemon the ms until it
    was written to the store, on disk, and shown in a state's phi (`track_event`)."""

    event_id: str
    t_pub: int
    base: dict[str, AgentState]
    written: dict[str, float]
    visible: dict[str, float]
    phi: dict[str, float]


def publish_event(
    observer: SwarmObserver,
    fleet: BenchFleet,
    agents: list[str],
    event_id: str,
    period: float,
    rng: random.Random,
    sink: Callable[[list[Received]], None],
) -> EventRun:
    """Publish one event as `swarmctl event ee` does, at a random phase of the daemons'
    ticks (`period` s), and time it at `agents` until they store it and show the new phi."""
    time.sleep(rng.uniform(0.0, period) + 0.2 * period)
    sink(observer.drain())  # the states from before the event
    base = {a: observer.states[a] for a in agents}
    event = Event(
        id=event_id,
        kind=rng.choice(("ee", "dd")),
        status="active",
        position=(rng.uniform(0.1, 0.9), rng.uniform(0.1, 0.9)),
        origin="bench",
        time=time.time(),
        revision=0,
    )
    payload = codec.encode(event)
    roots = {a: fleet.data_dir(a) for a in agents}
    t_pub = time.time_ns()
    observer.put(keys.event_key(SWARM, event_id), payload)
    written, visible, phi = track_event(observer, roots, event_id, base, t_pub, sink)
    return EventRun(event_id, t_pub, base, written, visible, phi)


def track_event(
    observer: SwarmObserver,
    roots: dict[str, Path],
    event_id: str,
    base: dict[str, AgentState],
    t_pub: int,
    sink: Callable[[list[Received]], None],
) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
    """Per daemon, ms from `t_pub` until: the first poll that finds the event in the store's
    journal (twice: written and on disk are one group commit now), the first state showing
    the new phi. Daemons missing after the timeout are absent."""
    written: dict[str, float] = {}
    visible: dict[str, float] = {}
    phi: dict[str, float] = {}
    deadline = time.monotonic() + EVENT_TIMEOUT_S
    # Read incrementally: rescanning every journal each millisecond kept this process on
    # the GIL, stamping the daemons' states late (notes/h-events-round4.md).
    tails = {agent: JournalTail(root) for agent, root in roots.items()}
    while time.monotonic() < deadline and (len(visible) < len(roots) or len(phi) < len(roots)):
        for agent, tail in tails.items():
            if agent in visible or ("event", event_id) not in tail.read():
                continue
            # The journal's mtime is too coarse (kernel ticks) to time one commit by.
            seen = time.time_ns()
            written[agent] = visible[agent] = (seen - t_pub) / 1e6
        items = observer.drain()
        sink(items)
        for item in items:
            if item.kind != "state" or item.agent in phi or item.agent not in base:
                continue
            state = observer.decode_state(item)
            before = base[item.agent]
            if (
                state is not None
                and state.phi_revision > before.phi_revision
                and state.events_known > before.events_known
            ):
                phi[item.agent] = (item.wall_ns - t_pub) / 1e6
        time.sleep(POLL_S)
    return written, visible, phi


# -- phase 3: load --------------------------------------------------------------------------


def unique_bytes(pid: int) -> int | None:
    """The pages only `pid` holds (USS: private clean + dirty, /proc/<pid>/smaps_rollup),
    in bytes; None where the kernel does not say. RSS also counts the shared libraries'
    pages (numpy, pydantic-core, zenoh, libpython), which every daemon on a host shares."""
    total = 0
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            for line in f:
                name, _, value = line.partition(":")
                if name in ("Private_Clean", "Private_Dirty"):
                    total += int(value.split()[0]) * 1024
    except (OSError, ValueError, IndexError):
        return None
    return total


def run_load(
    root: Path,
    daemons: int,
    seconds: float,
    watch: bool = True,
    ready_timeout: float = READY_TIMEOUT_S,
) -> dict[str, Any]:
    """The load window; `watch` False observes as a peer does (1 Hz sync states), so the
    daemons run as with no operator watching."""
    fleet = BenchFleet(root, daemons, rate_hz=10.0, state_publish_hz=10.0)
    fleet.start()
    try:
        with SwarmObserver(SWARM, fleet.endpoints, watch=watch) as observer:
            ready_s = wait_ready(fleet, observer, ready_timeout)
            settle_end = time.monotonic() + SETTLE_S
            while time.monotonic() < settle_end:
                observer.drain()
                time.sleep(0.02)
            pids = fleet.pids()
            ck = CkLatency(observer)
            traffic = Traffic()
            first = dict(observer.states)
            meter = CpuMeter(pids.values())
            tcp0 = tcp_bytes_sent(pids.values())
            t0 = time.monotonic()
            end = t0 + seconds
            while time.monotonic() < end:
                items = observer.drain()
                ck(items)
                traffic(items)
                time.sleep(0.02)
            elapsed = time.monotonic() - t0
            cpu = meter.read()
            tcp1 = tcp_bytes_sent(pids.values())
            memory = {a: memory_bytes(p) for a, p in pids.items()}
            unique = {a: unique_bytes(p) for a, p in pids.items()}
            items = observer.drain()
            ck(items)
            traffic(items)
            last = dict(observer.states)
            fleet.check_running()
    finally:
        fleet.stop()
    per_agent: dict[str, dict[str, Any]] = {}
    for agent, pid in sorted(pids.items()):
        begin, final = first[agent].loop, last[agent].loop
        ticks = final.ticks - begin.ticks
        overruns = final.overruns - begin.overruns
        uss = unique[agent]
        entry: dict[str, Any] = {
            "cpu_pct": round(cpu["per_pid"][pid], 2),
            "rss_mb": round(memory[agent].get("VmRSS", 0) / 2**20, 1),
            "peak_rss_mb": round(memory[agent].get("VmHWM", 0) / 2**20, 1),
            "uss_mb": round(uss / 2**20, 1) if uss is not None else None,
            # CPU per tick worked: a starved fleet that skips ticks shows a lower CPU %.
            "cpu_ms_per_tick": (
                round(10.0 * cpu["per_pid"][pid] * elapsed / ticks, 3) if ticks else None
            ),
            "ticks": ticks,
            "overruns": overruns,
            "overrun_pct": round(100.0 * overruns / ticks, 3) if ticks else None,
            "ticks_since_start": final.ticks,
            "overruns_since_start": final.overruns,
            "jitter_ms_p99": round(final.jitter_ms_p99, 3),
            "tick_work_ms": round(final.last_tick_ms, 3),
            "received_hz": round((final.received - begin.received) / elapsed, 2),
            "received_bytes_per_s": round(
                (final.received_bytes - begin.received_bytes) / elapsed, 1
            ),
        }
        for kind in ("ck", "state"):
            count = traffic.samples.get((agent, kind), 0)
            size = traffic.bytes.get((agent, kind), 0)
            entry[f"{kind}_hz"] = round(count / elapsed, 3)
            entry[f"{kind}_payload_bytes"] = round(size / count, 1) if count else None
            entry[f"{kind}_bytes_per_s"] = round(size / elapsed, 1)
        ck_size = entry["ck_payload_bytes"]
        entry["ck_bytes_per_s_nominal"] = (
            round(ck_size * CK_PUBLISH_HZ, 1) if ck_size is not None else None
        )
        # In a peer mesh each sample goes once to every peer that subscribes (and here).
        entry["ck_bytes_per_s_to_peers"] = round(entry["ck_bytes_per_s"] * (daemons - 1), 1)
        if tcp0 is not None and tcp1 is not None:
            entry["tcp_sent_bytes_per_s"] = round((tcp1[pid] - tcp0[pid]) / elapsed, 1)
        per_agent[agent] = entry

    def column(name: str) -> list[float]:
        return [float(e[name]) for e in per_agent.values() if e.get(name) is not None]

    totals = {
        name: {
            "mean": round(float(np.mean(column(name))), 3),
            "max": round(float(np.max(column(name))), 3),
        }
        for name in (
            "cpu_pct",
            "cpu_ms_per_tick",
            "rss_mb",
            "peak_rss_mb",
            "uss_mb",
            "overrun_pct",
            "ck_bytes_per_s",
            "ck_payload_bytes",
            "ck_hz",
            "ck_bytes_per_s_nominal",
            "state_bytes_per_s",
            "state_payload_bytes",
            "state_hz",
            "tcp_sent_bytes_per_s",
            "received_hz",
            "received_bytes_per_s",
        )
        if column(name)
    }
    return {
        "daemons": daemons,
        "rate_hz": 10.0,
        "ck_publish_hz": CK_PUBLISH_HZ,
        "state_publish_hz": 10.0,
        "watched": watch,
        "seconds": round(elapsed, 2),
        "ready_s": round(ready_s, 2),
        "cpus": os.cpu_count(),
        "host": host_summary(cpu),
        "ck_latency_ms": summary(ck.samples_ms),
        "per_agent_summary": totals,
        "per_agent": per_agent,
        "ticks": sum(int(e["ticks"]) for e in per_agent.values()),
        "overruns": sum(int(e["overruns"]) for e in per_agent.values()),
    }
