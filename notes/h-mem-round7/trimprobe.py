# ruff: noqa
# Measurement script of notes/h-mem-round7.md (run with the venv python).
# python trimprobe.py OUTDIR: two bench daemons; r01 runs in a wrapper that, after 8 s running,
# prints glibc's mallinfo2 (heap bytes in use / free) and RSS, calls malloc_trim(0), prints
# them again, then again 10 s and 20 s later (does the heap come back?).
import os, sys, subprocess
from pathlib import Path
from tools.bench.bus_fleet import BenchFleet

out = Path(sys.argv[1])
out.mkdir(parents=True, exist_ok=True)
fleet = BenchFleet(out / "fleet", 2, rate_hz=10.0, state_publish_hz=10.0)
fleet.daemons["r00"].start()
wrapper = r"""
import ctypes, os, sys, threading, time
class MI(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()]
libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MI
def rollup():
    d = {}
    for l in open("/proc/self/smaps_rollup"):
        p = l.split()
        if len(p) >= 2 and p[1].isdigit():
            d[p[0].rstrip(":")] = int(p[1]) / 1024
    return d
def show(label):
    m = libc.mallinfo2(); r = rollup()
    print(f"{label:14} RSS {r['Rss']:6.2f} anon {r['Anonymous']:6.2f}  main-arena {m.arena/2**20:6.2f} in use {m.uordblks/2**20:6.2f} free {m.fordblks/2**20:6.2f} top {m.keepcost/2**20:5.2f} mmapped {m.hblkhd/2**20:5.2f}", file=sys.stderr, flush=True)
def probe():
    time.sleep(8); show("8 s")
    if os.environ.get("TRIM", "1") == "1":
        libc.malloc_trim(0); show("trimmed")
    time.sleep(10); show("+10 s")
    time.sleep(10); show("+20 s")
    os._exit(0)
threading.Thread(target=probe, daemon=True).start()
from swarmd.cli import main
main(['run', '--config', sys.argv[1]])
"""
p = subprocess.run(
    [sys.executable, "-c", wrapper, str(fleet.root / "r01.toml")], stderr=subprocess.PIPE, text=True
)
fleet.stop()
print("\n".join(l for l in p.stderr.splitlines() if "RSS" in l))
