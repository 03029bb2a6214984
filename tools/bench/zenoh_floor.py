"""The transport's floor (#17): what a process costs that opens a Zenoh session as `swarmd`
does and carries a daemon's traffic, but does no work of its own.

``python -m tools.bench.zenoh_floor --daemons 16 --seconds 20 [--json]`` starts N member
processes (`tools.bench.zenoh_floor_member`, the same Python under ``-OO``), each with the
daemon's `ZenohConfig` as `tools.bench.bus_fleet.BenchFleet` builds it: a loopback TCP
listen port of its own, each pair linked once (it dials only higher ports, no gossip,
`tools.sim.fleet.mesh_zenoh(one_sided=True)`), lease, keep-alives and transport as the
daemon's defaults (or `--lease-ms`, `--keep-alive`, `--transport`), receive workers as the
bench fleet gives (`DEFAULT_RX_THREADS`, or N above it). Each declares what a daemon
declares (`swarmd.bus.SwarmBus`) and puts a daemon's payloads at a daemon's rates.

Near-state traffic: the members do not move, so each sits in a near cell (`swarmd.fanout`,
a 3x3 neighbourhood subscribed) that no other member's neighbourhood reaches, except
`--near-pairs` pairs that share a cell and so hear each other at the full rate. The default,
one pair per 4 members, gives 0.5 near peers per process: what a daemon of a 16 fleet heard
in `swarmctl bench bus` (0.5 near states a tick, notes/h-cpu-round7.md), so a process hears
(N - 1) * (c_k 1.67 + sync 1) + 10 * near peers messages a second (45 at 16).

Once every member has heard all the others (liveliness and c_k) and `SETTLE_S` passed, the
parent reads /proc/<pid>/task/*/stat of every member at the start and end of `--seconds`:
CPU in % of one core per process and per thread group (Zenoh names its threads ``rx-*``,
``tx-*``, ``net-*``, ``acc-*``, ``app-*``; ``main`` is the main thread; every other
thread, Python's, is ``python``), messages received per second, VmRSS, and the machine's
1-minute load. CPU is read three ways: each thread's utime + stime (``stat``, the figure
round 7's per-thread table used), each thread's run time from the scheduler (``schedstat``,
ns), and the whole process's utime + stime (/proc/<pid>/stat, what `swarmctl bench bus`
reads). The kernel rounds each thread's own total down to a 10-ms tick, so the threads'
``stat`` reads low for processes of many mostly idle threads (Zenoh's 16 receive workers);
``schedstat`` and the process's total agree with each other. Everything stays on 127.0.0.1;
every member is stopped at the end, on an error and on Ctrl-C.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import signal
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from types import FrameType
from typing import Any

from swarmd import defaults
from swarmd.config import ZenohConfig
from swarmd.fanout import SYNC_HZ
from swarmd.zenoh_runtime import DEFAULT_RX_THREADS
from tools.bench.arguments import bounded
from tools.bench.zenoh_floor_fleet import Fleet, MemberSpec
from tools.errors import UserError
from tools.ops.observe import SwarmObserver, cpu_seconds, memory_bytes

SWARM = "floor"
SETTLE_S = 2.0
LINK_TIMEOUT_S = 60.0
CK_BYTES = 571
"""A c_k's payload, bytes: K = 10 with a 12-point path (`swarmd.defaults`)."""
STATE_BYTES = 491
"""A state's payload, bytes: an `AgentState` naming 15 peers, encoded (`protocol.codec`)."""
FETCH_PERIOD_S = 10.0
"""Anti-entropy fetches, s: the daemon's `[loop] sync_period_s`."""
NEAR_PEERS_PER_DAEMON = 0.5
"""Near peers a bench daemon hears at the full rate at 16 (notes/h-cpu-round7.md)."""
GROUPS = ("main", "rx", "tx", "net", "acc", "app", "python")
TICKS_PER_S = os.sysconf("SC_CLK_TCK")


def thread_group(name: str, main: bool) -> str:
    """The group of a thread named `name` (its /proc comm); `main`: it is the main thread."""
    if main:
        return "main"
    for prefix in ("rx", "tx", "net", "acc", "app"):
        if name.startswith(prefix + "-"):
            return prefix
    return "python"


Sample = dict[int, tuple[str, int, int]]
"""Per thread id: (group, utime + stime in clock ticks, run time in ns from schedstat)."""


def thread_ticks(pid: int) -> Sample:
    """The CPU each thread of `pid` has used so far (`Sample`); {} once it is gone. The
    scheduler's run time (``schedstat``, ns, exact) is 0 where the kernel does not keep it;
    utime + stime (``stat``) count whole clock ticks (10 ms)."""
    out: Sample = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        base = f"/proc/{pid}/task/{tid}"
        try:
            text = Path(f"{base}/stat").read_text()
        except OSError:
            continue  # the thread ended meanwhile
        try:
            run_ns = int(Path(f"{base}/schedstat").read_text().split()[0])
        except (OSError, ValueError, IndexError):
            run_ns = 0
        name = text[text.index("(") + 1 : text.rindex(")")]
        fields = text[text.rindex(")") + 2 :].split()
        ticks = int(fields[11]) + int(fields[12])
        out[int(tid)] = (thread_group(name, int(tid) == pid), ticks, run_ns)
    return out


def group_cpu(
    before: Sample, after: Sample, seconds: float, exact: bool = False
) -> dict[str, float]:
    """% of one core per thread group between two `thread_ticks` (a thread that started in
    between counts from 0; one that ended is lost, a few ticks at most); `exact`: from the
    scheduler's run time instead of utime + stime."""
    out = dict.fromkeys(GROUPS, 0.0)
    for tid, (group, ticks, run_ns) in after.items():
        _, ticks0, run_ns0 = before.get(tid, (group, 0, 0))
        if exact:
            out[group] += 100.0 * (run_ns - run_ns0) / 1e9 / seconds
        else:
            out[group] += 100.0 * (ticks - ticks0) / TICKS_PER_S / seconds
    return out


def layout(count: int, pairs: int) -> list[tuple[int, int]]:
    """Each member's near cell: members 2i and 2i + 1 (i < `pairs`) share one, every cell
    two apart from the next, so no other neighbourhood (3x3 cells) reaches it."""
    cells: list[tuple[int, int]] = []
    slot = 0
    for member in range(count):
        if member < 2 * pairs and member % 2 == 1:
            cells.append(cells[-1])
            continue
        cells.append((1 + 2 * (slot % 5), 1 + 2 * (slot // 5)))
        slot += 1
    return cells


def expected_rate(count: int, near_peers: int, traffic: bool) -> float:
    """Messages a member should receive a second: every peer's c_k and sync state, and the
    states of its near peers at the tick rate."""
    if not traffic:
        return 0.0
    return (count - 1) * (defaults.CK_PUBLISH_HZ + SYNC_HZ) + near_peers * defaults.RATE_HZ


@dataclass(frozen=True)
class Options:
    daemons: int
    seconds: float
    keep_alive: int
    transport: str
    lease_ms: int
    traffic: bool
    near_pairs: int
    observer: bool = False
    """A session in this process that hears every sync state and c_k, as `swarmctl bench
    bus`'s observer does: one more link for every member (not measured itself)."""


def spread(values: Sequence[float]) -> dict[str, float]:
    """mean, min and max."""
    return {
        "mean": round(sum(values) / len(values), 3),
        "min": round(min(values), 3),
        "max": round(max(values), 3),
    }


def measure(options: Options) -> dict[str, Any]:
    """Start the members, wait until linked, settle, measure `options.seconds`, stop them."""
    count = options.daemons
    rx_threads = max(DEFAULT_RX_THREADS, count)
    cells = layout(count, options.near_pairs)
    near = [sum(1 for j, c in enumerate(cells) if j != i and c == cells[i]) for i in range(count)]
    specs = [
        MemberSpec(
            agent=f"f{i:02d}",
            cell=cells[i],
            args=[
                f"--lease-ms={options.lease_ms}",
                f"--keep-alive={options.keep_alive}",
                f"--transport={options.transport}",
                f"--rx-threads={rx_threads}",
                f"--ck-bytes={CK_BYTES}",
                f"--state-bytes={STATE_BYTES}",
                f"--fetch-period={FETCH_PERIOD_S}",
                *([] if options.traffic else ["--no-traffic"]),
            ],
        )
        for i in range(count)
    ]
    with contextlib.ExitStack() as stack:
        fleet = stack.enter_context(Fleet(SWARM, specs))
        idle = None
        heard = [0]  # what the observer heard in the window

        if options.observer:
            observer = stack.enter_context(SwarmObserver(SWARM, fleet.endpoints, watch=False))

            def idle() -> None:
                heard[0] += len(observer.drain())

        link_s = fleet.wait_linked(LINK_TIMEOUT_S + 2.0 * count)
        fleet.settle(SETTLE_S, idle)
        load_start = os.getloadavg()[0]
        pids = fleet.pids()
        first = fleet.mark()
        before = {p: thread_ticks(p) for p in pids}
        whole = {p: cpu_seconds(p) for p in pids}
        if idle is not None:
            idle()
            heard[0] = 0
        begin = fleet.clock()
        fleet.settle(options.seconds, idle)
        fleet.check_running()
        after = {p: thread_ticks(p) for p in pids}
        whole = {p: cpu_seconds(p) - whole[p] for p in pids}
        elapsed = fleet.clock() - begin
        last = fleet.mark()
        rss = [memory_bytes(p).get("VmRSS") for p in pids]
        load_end = os.getloadavg()[0]
        fleet.check_running()
    per_group = [group_cpu(before[p], after[p], elapsed) for p in pids]
    totals = [sum(g.values()) for g in per_group]
    exact = [group_cpu(before[p], after[p], elapsed, exact=True) for p in pids]
    exact_totals = [sum(g.values()) for g in exact]
    rates = [(last[i]["received"] - first[i]["received"]) / elapsed for i in range(count)]
    kinds = ("ck", "state", "alive", "other")
    by_kind = {
        k: round(sum(last[i][k] - first[i][k] for i in range(count)) / count / elapsed, 2)
        for k in kinds
    }
    queries = sum(last[i]["queries"] - first[i]["queries"] for i in range(count))
    expected = [expected_rate(count, near[i], options.traffic) for i in range(count)]
    return {
        "daemons": count,
        "seconds": round(elapsed, 2),
        "link_s": round(link_s, 2),
        "config": {
            "transport": options.transport,
            "lease_ms": options.lease_ms,
            "keep_alive": options.keep_alive,
            "rx_threads": rx_threads,
            "traffic": options.traffic,
            "near_pairs": options.near_pairs,
            "observer": options.observer,
            "ck_bytes": CK_BYTES,
            "state_bytes": STATE_BYTES,
        },
        "cpu_pct": spread(totals),
        "cpu_pct_by_group": {g: spread([c[g] for c in per_group]) for g in GROUPS},
        # The process's own total: the kernel sums its threads' exact run times before it
        # rounds to ticks, where the threads' own totals each lose up to a tick.
        "cpu_pct_process_stat": spread([100.0 * whole[p] / elapsed for p in pids]),
        "cpu_pct_schedstat": spread(exact_totals),
        "cpu_pct_schedstat_by_group": {g: spread([c[g] for c in exact]) for g in GROUPS},
        "received_per_s": spread(rates),
        "received_per_s_by_kind": by_kind,
        "expected_received_per_s": round(sum(expected) / count, 2),
        "queries_per_s": round(queries / count / elapsed, 2),
        "observer_received_per_s": round(heard[0] / elapsed, 2) if options.observer else None,
        "rss_mb": spread([r / 2**20 for r in rss if r is not None]) if any(rss) else None,
        "load_1m": {"start": round(load_start, 2), "end": round(load_end, 2)},
        "cpus": os.cpu_count(),
        "pids": pids,
    }


def render(result: dict[str, Any]) -> str:
    """The result as a few lines of text."""
    config = result["config"]
    lines = [
        f"zenoh floor: {result['daemons']} processes, {result['seconds']} s "
        f"(linked in {result['link_s']} s), {config['transport']}, lease "
        f"{config['lease_ms']} ms, keep_alive {config['keep_alive']}, rx_threads "
        f"{config['rx_threads']}, traffic {'on' if config['traffic'] else 'off'}"
        f" (near pairs {config['near_pairs']}), observer {'on' if config['observer'] else 'off'}",
        f"load (1 min) {result['load_1m']['start']} -> {result['load_1m']['end']}, "
        f"{result['cpus']} cpus",
        f"{'% of a core per process':<26}{'stat':>8}{'min':>8}{'max':>8}"
        f"{'schedstat':>11}{'min':>8}{'max':>8}",
    ]
    exact = result["cpu_pct_schedstat_by_group"]
    rows = [("total (threads' stat)", result["cpu_pct"], result["cpu_pct_schedstat"])]
    rows += [(g, v, exact[g]) for g, v in result["cpu_pct_by_group"].items()]
    for name, value, ns in rows:
        lines.append(
            f"  {name:<24}{value['mean']:>8.3f}{value['min']:>8.3f}{value['max']:>8.3f}"
            f"{ns['mean']:>11.3f}{ns['min']:>8.3f}{ns['max']:>8.3f}"
        )
    whole = result["cpu_pct_process_stat"]
    lines.append(
        f"  {'total (process stat)':<24}{whole['mean']:>8.3f}{whole['min']:>8.3f}"
        f"{whole['max']:>8.3f}"
    )
    received = result["received_per_s"]
    kinds = ", ".join(f"{k} {v}" for k, v in result["received_per_s_by_kind"].items())
    lines.append(
        f"received/s per process: mean {received['mean']:.2f} (min {received['min']:.2f}, "
        f"max {received['max']:.2f}; expected {result['expected_received_per_s']}): {kinds}; "
        f"queries {result['queries_per_s']}/s (not counted, as the daemon counts none)"
    )
    if result["observer_received_per_s"] is not None:
        lines.append(f"the observer heard {result['observer_received_per_s']}/s")
    if result["rss_mb"] is not None:
        rss = result["rss_mb"]
        lines.append(f"RSS MB: mean {rss['mean']:.1f} (min {rss['min']:.1f}, max {rss['max']:.1f})")
    return "\n".join(lines)


def parse_options(argv: list[str]) -> tuple[Options, bool]:
    """(Options, --json) from the command line; argparse exits 2 on a bad one."""
    zenoh = ZenohConfig()
    parser = argparse.ArgumentParser(
        prog="python -m tools.bench.zenoh_floor",
        description="CPU of Zenoh sessions carrying a daemon's traffic, with no daemon.",
    )
    parser.add_argument("--daemons", type=bounded(int, 2, 64), default=16)
    parser.add_argument(
        "--seconds", type=bounded(float, 0.5, 600.0), default=20.0, help="measured window"
    )
    parser.add_argument("--keep-alive", type=bounded(int, 1, 16), default=zenoh.keep_alive)
    parser.add_argument("--transport", choices=("universal", "lowlatency"), default=zenoh.transport)
    parser.add_argument("--lease-ms", type=bounded(int, 100, 60000), default=zenoh.lease_ms)
    parser.add_argument(
        "--near-pairs",
        type=bounded(int, 0, 32),
        default=None,
        help="pairs that hear each other's near states at 10 Hz (default: one per 4)",
    )
    parser.add_argument("--no-traffic", action="store_true", help="sessions and links only")
    parser.add_argument(
        "--observer",
        action="store_true",
        help="add bench bus's observer (a session hearing sync states and c_k) in this process",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    pairs: int = args.near_pairs
    if pairs is None:
        pairs = round(args.daemons * NEAR_PEERS_PER_DAEMON / 2)
    elif 2 * pairs > args.daemons:
        parser.error(f"--near-pairs {pairs} needs {2 * pairs} daemons")
    options = Options(
        daemons=args.daemons,
        seconds=args.seconds,
        keep_alive=args.keep_alive,
        transport=args.transport,
        lease_ms=args.lease_ms,
        traffic=not args.no_traffic,
        near_pairs=pairs,
        observer=args.observer,
    )
    return options, args.json


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt  # SIGTERM ends the run as Ctrl-C does: every member stopped


def main(argv: list[str]) -> int:
    options, as_json = parse_options(argv)
    signal.signal(signal.SIGTERM, _interrupt)
    try:
        result = measure(options)
    except UserError as err:
        print(f"Error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print("interrupted: every member stopped", file=sys.stderr)
        return 130
    print(json.dumps(result) if as_json else render(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
