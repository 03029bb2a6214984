# ruff: noqa
# Measurement script of notes/h-rss-round8.md (venv python; smaps.py from notes/h-mem-round7 copied to /tmp/hrss/scripts).
# python solo2.py TREE SECONDS [REPEAT]: one daemon of TREE alone, started as the bench starts it
# (`python -m swarmd.cli run --config`, which restarts itself under -OO); its smaps read from
# outside after SECONDS.
import os, subprocess, sys, json, shutil, tempfile, time

sys.path.insert(0, "/tmp/hrss/scripts")
import smaps

tree = sys.argv[1]
secs = float(sys.argv[2])
rep = int(sys.argv[3]) if len(sys.argv) > 3 else 1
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
    mode = os.environ.get("SOLO_MODE", "m")
    cmd = {
        "m": [sys.executable, "-m", "swarmd.cli", "run", "--config", d + "/c.toml"],
        "OOm": [sys.executable, "-OO", "-m", "swarmd.cli", "run", "--config", d + "/c.toml"],
        "OOc": [
            sys.executable,
            "-OO",
            "-c",
            "import sys; from swarmd.cli import main; main(sys.argv[1:])",
            "run",
            "--config",
            d + "/c.toml",
        ],
    }[mode]
    p = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env, cwd="/tmp"
    )
    time.sleep(secs)
    br = smaps.breakdown(p.pid)
    r = {k: v["rss_kb"] / 1024 for k, v in br.items()}
    r["rss"] = sum(r.values())
    p.terminate()
    p.wait(20)
    res.append(r)
    shutil.rmtree(d)
keys = [
    "rss",
    "anon other (obmalloc, numpy, mmap'd malloc)",
    "heap (brk: main arena)",
    "lib zenoh",
    "lib numpy+openblas",
    "lib other",
    "malloc arena (thread)",
]
print(
    f"{tree:16}",
    " ".join(f"{k[:12]}={sum(r.get(k, 0) for r in res) / len(res):.2f}" for k in keys),
    "heaps",
    [round(r["heap (brk: main arena)"], 2) for r in res],
    "load",
    round(os.getloadavg()[0], 2),
)
