# ruff: noqa
# Measurement script of notes/h-rss-round8.md (venv python; smaps.py from notes/h-mem-round7 copied to /tmp/hrss/scripts).
# python fleetheap.py OUTDIR N T1,T2,...: an N-daemon bench fleet, every daemon through a wrapper
# (python -OO, as `swarmd run` restarts itself) that at each Ti seconds after its start writes a
# JSON line: RSS, USS, smaps breakdown, mallinfo2 (brk heap in use/free). Prints means per Ti.
import json, os, subprocess, sys, tempfile, time, collections
from pathlib import Path
import swarmd
from tools.bench.bus_fleet import BenchFleet

out = Path(sys.argv[1])
out.mkdir(parents=True, exist_ok=True)
n = int(sys.argv[2])
times = [float(x) for x in sys.argv[3].split(",")]
root = Path(tempfile.mkdtemp(prefix="fh-", dir="/tmp/hrss"))
print("code from", swarmd.__file__, "load", os.getloadavg(), flush=True)
fleet = BenchFleet(root, n, rate_hz=10.0, state_publish_hz=10.0)
W = r"""
import os, sys, threading, time, ctypes, json
sys.path.insert(0, "/tmp/hrss/scripts")
OUT, TIMES = sys.argv[2], json.loads(sys.argv[3])
def dump():
    import smaps
    class MI(ctypes.Structure):
        _fields_ = [(k, ctypes.c_size_t) for k in "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()]
    libc = ctypes.CDLL(None); libc.mallinfo2.restype = MI
    t0 = time.monotonic()
    for t in TIMES:
        time.sleep(max(0, t0 + t - time.monotonic()))
        m = libc.mallinfo2()
        r = {l.split(":")[0]: int(l.split()[1]) for l in open("/proc/self/smaps_rollup") if l.strip().endswith("kB")}
        br = smaps.breakdown(os.getpid())
        rec = {"t": t, "rss": r["Rss"] / 1024, "uss": (r["Private_Clean"] + r["Private_Dirty"]) / 1024,
               "heap_used": m.uordblks / 2**20, "heap_free": m.fordblks / 2**20, "heap_top": m.keepcost / 2**20,
               "mmapped": m.hblkhd / 2**20, "mods": len(sys.modules)}
        for k, v in br.items(): rec[k] = v["rss_kb"] / 1024
        with open(OUT, "a") as f: f.write(json.dumps(rec) + "\n")
threading.Thread(target=dump, daemon=True).start()
from swarmd.cli import main
main(["run", "--config", sys.argv[1]])
"""
procs = []
env = dict(os.environ, PYTHONUNBUFFERED="1")
for a in fleet.daemons:
    f = out / f"{a}.jsonl"
    if f.exists():
        f.unlink()
    log = open(out / f"{a}.log", "wb")
    procs.append(
        subprocess.Popen(
            [sys.executable, "-OO", "-c", W, str(root / f"{a}.toml"), str(f), json.dumps(times)],
            stdout=log,
            stderr=subprocess.STDOUT,
            env=env,
        )
    )
time.sleep(max(times) + 3)
for p in procs:
    p.terminate()
for p in procs:
    p.wait(30)
rows = collections.defaultdict(list)
for a in fleet.daemons:
    for line in open(out / f"{a}.jsonl"):
        r = json.loads(line)
        rows[r["t"]].append(r)
keys = [
    "rss",
    "uss",
    "heap (brk: main arena)",
    "heap_used",
    "heap_free",
    "heap_top",
    "anon other (obmalloc, numpy, mmap'd malloc)",
    "lib zenoh",
    "malloc arena (thread)",
    "mmapped",
]
for t in times:
    rs = rows[t]
    print(
        f"t={t:4.0f} n={len(rs)} "
        + " ".join(f"{k[:10]}={sum(r.get(k, 0) for r in rs) / len(rs):.2f}" for k in keys)
    )
print("load", os.getloadavg())
