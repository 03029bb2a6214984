# ruff: noqa
# python solo.py TREE SECONDS [REPEAT]: one daemon of TREE alone (config cfg1/r03.toml, fresh data
# dir), run as `swarmd run` under -OO; after SECONDS: RSS, USS, anon, brk heap, python arenas.
import os, subprocess, sys, json, shutil, tempfile

tree = sys.argv[1]
secs = sys.argv[2]
rep = int(sys.argv[3]) if len(sys.argv) > 3 else 1
W = r"""
import os, sys, threading, time, json
sys.path.insert(0, "/tmp/hrss/scripts")
def dump():
    if os.environ.get("SOLO_TRIM"):
        time.sleep(float(os.environ["SOLO_TRIM"]))
        import ctypes; ctypes.CDLL(None).malloc_trim(0)
        time.sleep(%s - float(os.environ["SOLO_TRIM"]))
    else:
        time.sleep(%s)
    import smaps
    br = smaps.breakdown(os.getpid())
    r = {l.split(":")[0]: int(l.split()[1]) for l in open("/proc/self/smaps_rollup") if l.strip().endswith("kB")}
    out = {"rss": r["Rss"]/1024, "uss": (r["Private_Clean"]+r["Private_Dirty"])/1024, "mods": len(sys.modules)}
    for k, v in br.items(): out[k] = v["rss_kb"]/1024
    if os.environ.get("SOLO_LIBS"):
        import collections
        per = collections.Counter()
        for m in smaps.mappings(os.getpid()):
            if m["path"]: per[m["path"]] += m.get("Rss", 0)
        for k, v in per.most_common(80): print(f"LIB {v:6d} kB {k}", flush=True)
    print("SOLO", json.dumps(out), flush=True)
    os._exit(0)
threading.Thread(target=dump, daemon=True).start()
from swarmd.cli import main
main(["run", "--config", sys.argv[1]])
""" % (secs, secs)
res = []
for i in range(rep):
    d = tempfile.mkdtemp(prefix="solo-", dir="/tmp/hrss")
    cfg = (
        open("/tmp/hrss/cfg1/r03.toml")
        .read()
        .replace("/tmp/hrss/inside-xguv9tsr/r03-data", d + "/data")
    )
    open(d + "/c.toml", "w").write(cfg)
    env = dict(os.environ, PYTHONSAFEPATH="1", PYTHONPATH=tree)
    p = subprocess.run(
        [sys.executable, "-OO", "-c", W, d + "/c.toml"],
        capture_output=True,
        text=True,
        env=env,
        cwd="/tmp",
    )
    if os.environ.get("SOLO_LIBS"):
        print("\n".join(l for l in p.stdout.splitlines() if l.startswith("LIB")))
    line = [l for l in p.stdout.splitlines() + p.stderr.splitlines() if l.startswith("SOLO")]
    if not line:
        print(p.stderr[-2000:])
        continue
    r = json.loads(line[0][5:])
    res.append(r)
    shutil.rmtree(d)
keys = [
    "rss",
    "uss",
    "mods",
    "anon other (obmalloc, numpy, mmap'd malloc)",
    "heap (brk: main arena)",
    "lib zenoh",
    "lib numpy+openblas",
    "lib pydantic_core",
    "lib other",
    "malloc arena (thread)",
]
print(
    tree,
    " ".join(f"{k[:12]}={sum(r.get(k, 0) for r in res) / len(res):.2f}" for k in keys),
    "load",
    os.getloadavg()[0],
)
