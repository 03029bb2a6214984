"""A bench fleet's CPU per thread: N daemons of `swarmctl bench bus`'s load window (unwatched),
after they mesh and settle, /proc/<pid>/task/*/stat sampled at the start and end of S seconds.
Prints per thread name (Zenoh's threads are named; the loop is the main thread, tid == pid;
other Python threads show as "python*") the mean % of a core per daemon, then the load.

Usage: python notes/h-cpu7/threads.py ROOT [DAEMONS] [SECONDS]
SPY=K in the environment also samples the first K daemons with py-spy (raw stacks with
thread ids, 250 Hz, non-blocking) into ROOT/spy<i>.txt.
"""

import collections
import json
import os
import sys
import time
from pathlib import Path

from tools.bench.bus_fleet import SETTLE_S, SWARM, BenchFleet, wait_ready
from tools.ops.observe import SwarmObserver

TICKS = os.sysconf("SC_CLK_TCK")


def threads(pid: int) -> dict[tuple[str, int], int]:
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            text = Path(f"/proc/{pid}/task/{tid}/stat").read_text()
        except OSError:
            continue
        name = text[text.index("(") + 1 : text.rindex(")")]
        rest = text[text.rindex(")") + 2 :].split()
        cpu = int(rest[11]) + int(rest[12])
        switches = 0
        try:
            for line in Path(f"/proc/{pid}/task/{tid}/status").read_text().splitlines():
                if line.startswith(("voluntary_ctxt_switches", "nonvoluntary_ctxt_switches")):
                    switches += int(line.split()[1])
        except OSError:
            pass
        if int(tid) == pid:
            name = "LOOP(main)"
        out[(name, int(tid))] = (cpu, switches)
    return out


def group(name: str) -> str:
    for prefix in ("rx-", "tx-", "net-", "acc-", "app-"):
        if name.startswith(prefix):
            return prefix + "*"
    return name


root = Path(sys.argv[1])
root.mkdir(parents=True, exist_ok=True)
n = int(sys.argv[2]) if len(sys.argv) > 2 else 16
seconds = float(sys.argv[3]) if len(sys.argv) > 3 else 20.0
load0 = os.getloadavg()[0]
fleet = BenchFleet(root, n, rate_hz=10.0, state_publish_hz=10.0)
fleet.start()
try:
    with SwarmObserver(SWARM, fleet.endpoints, watch=False) as observer:
        wait_ready(fleet, observer, 240.0)
        end = time.monotonic() + SETTLE_S
        while time.monotonic() < end:
            observer.drain()
            time.sleep(0.02)
        pids = fleet.pids()
        first = {p: threads(p) for p in pids.values()}
        s0 = {a: observer.states[a].loop for a in pids}
        spies = []
        if os.environ.get("SPY"):
            import subprocess

            spy = str(Path(sys.executable).parent / "py-spy")
            for i, pid in enumerate(list(pids.values())[: int(os.environ["SPY"])]):
                spies.append(
                    subprocess.Popen(
                        [
                            spy,
                            "record",
                            "--nonblocking",
                            "--threads",
                            "--rate",
                            "250",
                            "--format",
                            "raw",
                            "--duration",
                            str(int(seconds)),
                            "-o",
                            str(root / f"spy{i}.txt"),
                            "--pid",
                            str(pid),
                        ],
                        stdout=subprocess.DEVNULL,
                        stderr=subprocess.DEVNULL,
                    )
                )
        t0 = time.monotonic()
        end = t0 + seconds
        while time.monotonic() < end:
            observer.drain()
            time.sleep(0.02)
        last = {p: threads(p) for p in pids.values()}
        elapsed = time.monotonic() - t0
        s1 = {a: observer.states[a].loop for a in pids}
        for p in spies:
            p.wait(60)
finally:
    fleet.stop()
per = collections.defaultdict(float)
wakes = collections.defaultdict(float)
count = collections.defaultdict(int)
for pid in pids.values():
    seen = collections.Counter()
    for key, (cpu, switches) in last[pid].items():
        cpu0, switches0 = first[pid].get(key, (0, 0))
        g = group(key[0])
        per[g] += cpu - cpu0
        wakes[g] += switches - switches0
        seen[g] += 1
    for g, c in seen.items():
        count[g] += c
total = sum(per.values())
ticks = sum(s1[a].ticks - s0[a].ticks for a in pids)
over = sum(s1[a].overruns - s0[a].overruns for a in pids)
rows = []
for g, d in sorted(per.items(), key=lambda kv: -kv[1]):
    pct = 100.0 * d / TICKS / elapsed / n
    rows.append((g, round(pct, 3), round(count[g] / n, 1)))
    per_tick = wakes[g] / max(ticks, 1)
    print(
        f"{g:24s} {pct:6.3f} % of a core per daemon  ({count[g] / n:.1f} threads each, "
        f"{per_tick:.1f} context switches a tick)"
    )
pct_total = 100.0 * total / TICKS / elapsed / n
print(
    f"{'TOTAL':24s} {pct_total:6.3f} %; ticks {ticks}, overruns {over}"
    f" ({100 * over / max(ticks, 1):.2f} %)"
)
print(f"load {load0:.2f} -> {os.getloadavg()[0]:.2f}")
(root / "threads.json").write_text(json.dumps({"rows": rows, "total": pct_total, "n": n}))
