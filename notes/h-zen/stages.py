# ruff: noqa
# Measurement script of notes/h-zen.md (copied from notes/h-mem-round4/) (run with the venv python; see the note).
"""python stages.py CONFIG [SECONDS]: a daemon in this process; smaps breakdown after imports,
after Daemon(), and while running."""

import os
import signal
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import smaps


def show(label):
    b = smaps.breakdown(os.getpid())
    tot = sum(d["rss_kb"] for d in b.values()) / 1024
    uss = sum(d["uss_kb"] for d in b.values()) / 1024
    keys = [
        "anon other (obmalloc, numpy, mmap'd malloc)",
        "heap (brk: main arena)",
        "malloc arena (thread)",
        "lib zenoh",
        "lib numpy+openblas",
        "lib python",
        "lib pydantic_core",
        "stack 2MiB (rust/tokio)",
    ]
    short = ["anon", "heap", "arenas", "zenoh", "numpy", "python", "pyd_core", "rstack"]
    cells = " ".join(
        f"{s} {b.get(k, {}).get('rss_kb', 0) / 1024:5.1f}" for k, s in zip(keys, short)
    )
    print(
        f"{label:22} RSS {tot:5.1f} USS {uss:5.1f} thr {len(os.listdir('/proc/self/task')):3} | {cells}",
        flush=True,
    )


show("start")

show("argparse")
from swarmd.config import load_config
from swarmd.daemon import Daemon

show("imports")
from pathlib import Path

cfg = load_config(Path(sys.argv[1]))
show("config")
d = Daemon(cfg)
show("Daemon()")
secs = float(sys.argv[2]) if len(sys.argv) > 2 else 10


def watch():
    t0 = time.monotonic()
    for t in (0.5, 1, 2, 4, 8, secs):
        time.sleep(max(0, t0 + t - time.monotonic()))
        show(f"running {t:g} s")
        if os.environ.get("TRIM") and t == 4:
            import ctypes

            ctypes.CDLL("libc.so.6").malloc_trim(0)
            show("after malloc_trim")
    os.kill(os.getpid(), signal.SIGTERM)


d.install_signal_handlers()
threading.Thread(target=watch, daemon=True).start()
d.run()
show("stopped")
os._exit(0)
