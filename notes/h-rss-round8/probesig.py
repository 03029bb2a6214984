# ruff: noqa
# Measurement script of notes/h-rss-round8.md: round 7's probe.py, plus SIGUSR2 to every daemon before the read (with exp_patch.py: mallinfo2).
"""python probe.py N SECONDS OUT.json [--hold S]: start N bench daemons of the code on sys.path,
wait until meshed, then measure over SECONDS: per-thread CPU (by thread name), RSS/USS, smaps
breakdown, overruns. Run base as PYTHONSAFEPATH=1 PYTHONPATH=/tmp/mem-base from /tmp."""

import collections
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import smaps

import swarmd
from tools.bench.bus_fleet import SWARM, BenchFleet, wait_ready
from tools.ops.observe import SwarmObserver

N = int(sys.argv[1])
SECONDS = float(sys.argv[2])
OUT = sys.argv[3]
HOLD = float(sys.argv[sys.argv.index("--hold") + 1]) if "--hold" in sys.argv else 0.0
TICK = os.sysconf("SC_CLK_TCK")


def threads(pid):
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                s = f.read()
            comm = s[s.index("(") + 1 : s.rindex(")")]
            rest = s[s.rindex(")") + 2 :].split()
            out[tid] = (comm, int(rest[11]) + int(rest[12]))
        except (FileNotFoundError, ProcessLookupError):
            pass
    return out


def group(name):
    return re.sub(r"[-_ ]?\d+$", "", name)


def status(pid):
    d = {}
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            k, _, v = line.partition(":")
            d[k] = v.strip()
    return d


scratch = Path(os.environ.get("PROBE_DIR", "/tmp/mem"))  # H-zen ran it with /tmp/zen
scratch.mkdir(parents=True, exist_ok=True)
root = Path(tempfile.mkdtemp(prefix=f"probe{N}-", dir=scratch))
print("code from", swarmd.__file__, "load", os.getloadavg(), flush=True)
extra = json.loads(os.environ.get("PROBE_ZENOH", "{}"))
if extra:
    from tools.bench.bus_fleet import CK_PUBLISH_HZ
    from tools.bench.fleet import LoopbackFleet

    fleet = LoopbackFleet(
        root,
        N,
        SWARM,
        {"loop": {"rate_hz": 10.0, "ck_publish_hz": CK_PUBLISH_HZ, "state_publish_hz": 10.0}},
        extra={"zenoh": extra},
        one_sided=True,
    )
else:
    fleet = BenchFleet(root, N, rate_hz=10.0, state_publish_hz=10.0)
t_start = time.monotonic()
fleet.start()
try:
    with SwarmObserver(SWARM, fleet.endpoints, watch=False) as obs:
        ready = wait_ready(fleet, obs, max(90.0, 6.0 * N))
        print(f"meshed after {ready:.1f} s", flush=True)
        end = time.monotonic() + 3.0
        while time.monotonic() < end:
            obs.drain()
            time.sleep(0.02)
        pids = fleet.pids()
        first = dict(obs.states)
        t0 = {p: threads(p) for p in pids.values()}
        w0 = time.monotonic()
        load0 = os.getloadavg()[0]
        end = w0 + SECONDS
        while time.monotonic() < end:
            obs.drain()
            time.sleep(0.02)
        el = time.monotonic() - w0
        t1 = {p: threads(p) for p in pids.values()}
        obs.drain()
        last = dict(obs.states)
        load1 = os.getloadavg()[0]
        import signal as _sg

        for p in pids.values():
            os.kill(p, _sg.SIGUSR2)
        time.sleep(1.0)
        mem = {a: status(p) for a, p in pids.items()}
        br = collections.defaultdict(collections.Counter)
        for p in pids.values():
            for c, d in smaps.breakdown(p).items():
                br[c].update(d)
        if HOLD:
            print("holding; pids", pids, flush=True)
            end = time.monotonic() + HOLD
            while time.monotonic() < end:
                obs.drain()
                time.sleep(0.05)
finally:
    fleet.stop()
# thread cpu grouped
cpu = collections.Counter()
nthreads = collections.Counter()
for p in pids.values():
    for tid, (comm, ticks) in t1[p].items():
        prev = t0[p].get(tid, (comm, 0))[1]
        cpu[group(comm)] += (ticks - prev) / TICK / el * 100 / N
        nthreads[group(comm)] += 1 / N
ticks = sum(last[a].loop.ticks - first[a].loop.ticks for a in pids)
over = sum(last[a].loop.overruns - first[a].loop.overruns for a in pids)
res = {
    "code": swarmd.__file__,
    "N": N,
    "load": [load0, load1],
    "elapsed": el,
    "overrun_pct": 100 * over / ticks if ticks else None,
    "rss_mb": sum(int(m["VmRSS"].split()[0]) for m in mem.values()) / N / 1024,
    "hwm_mb": sum(int(m["VmHWM"].split()[0]) for m in mem.values()) / N / 1024,
    "threads": sum(int(m["Threads"]) for m in mem.values()) / N,
    "thread_cpu_pct": dict(cpu.most_common()),
    "thread_count": dict(nthreads),
    "smaps": {c: {k: v / N for k, v in d.items()} for c, d in br.items()},
}
res["uss_mb"] = sum(d["uss_kb"] for d in res["smaps"].values()) / 1024
res["cpu_pct"] = sum(cpu.values())
Path(OUT).write_text(json.dumps(res, indent=1))
print(
    json.dumps(
        {k: res[k] for k in ("N", "load", "overrun_pct", "rss_mb", "uss_mb", "threads", "cpu_pct")}
    )
)
print(
    "threads by name: "
    + ", ".join(f"{k} {nthreads[k]:.0f}x {v:.2f}%" for k, v in cpu.most_common())
)
for c, d in sorted(res["smaps"].items(), key=lambda kv: -kv[1]["rss_kb"]):
    print(
        f"  {c:45} RSS {d['rss_kb'] / 1024:6.2f} USS {d['uss_kb'] / 1024:6.2f} virt {d['virt_kb'] / 1024:7.1f} n {d['n']:.0f}"
    )
