# ruff: noqa
# Measurement script of notes/h-zen.md (run with the venv python).
"""python heap_by_module.py CONFIG SECONDS: tracemalloc from the first import on; one daemon in
this process; after SECONDS running, the Python heap by the file that allocated it (grouped
by package) and the number of pydantic models built."""

import tracemalloc

from swarmd.startup_env import prepare_process

prepare_process()
tracemalloc.start(1)
import collections
import os
import signal
import sys
import threading
import time
from pathlib import Path

from swarmd.config import load_config
from swarmd.daemon import Daemon

snap_imports = tracemalloc.take_snapshot()
d = Daemon(load_config(Path(sys.argv[1])))
secs = float(sys.argv[2])


def group(fn):
    if "site-packages/" in fn:
        rest = fn.split("site-packages/")[1]
        return rest.split("/")[0]
    if "/python3.11/" in fn:
        return "stdlib:" + fn.split("/python3.11/")[1].split("/")[0]
    for top in ("swarmd", "agents", "protocol", "tools"):
        if f"/{top}/" in fn:
            return top + "/" + fn.split(f"/{top}/")[1]
    return fn


def report(snap, label):
    by = collections.Counter()
    for st in snap.statistics("filename"):
        by[group(st.traceback[0].filename)] += st.size
    total = sum(by.values())
    print(f"== {label}: traced {total / 1e6:.1f} MB")
    for k, v in by.most_common(25):
        print(f"  {v / 1e6:6.2f} MB  {k}")


def watch():
    time.sleep(secs)
    report(snap_imports, "after imports")
    report(tracemalloc.take_snapshot(), f"running {secs:g} s")
    from pydantic import BaseModel

    seen, todo = set(), [BaseModel]
    while todo:
        c = todo.pop()
        for s in c.__subclasses__():
            if s not in seen:
                seen.add(s)
                todo.append(s)
    mods = collections.Counter(c.__module__ for c in seen)
    print("pydantic models:", len(seen), mods.most_common())
    os.kill(os.getpid(), signal.SIGTERM)


d.install_signal_handlers()
threading.Thread(target=watch, daemon=True).start()
d.run()
os._exit(0)
