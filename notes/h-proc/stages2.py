# ruff: noqa
# Measurement script of notes/h-proc.md (run with the venv python).
# python stages2.py CONFIG SECONDS: one daemon in-process after prepare_process; per stage USS and
# the Python heap tracemalloc sees (the rest of a stage's USS growth is C/Rust memory or library data).
import sys, os, time, threading, signal
from swarmd.startup_env import prepare_process

prepare_process()
import tracemalloc

TRACE = os.environ.get("TRACE") == "1"
if TRACE:
    tracemalloc.start(1)


def uss():
    t = 0
    for l in open("/proc/self/smaps_rollup"):
        if l.startswith(("Private_Clean", "Private_Dirty")):
            t += int(l.split()[1])
    return t / 1024


last = [uss(), 0.0]


def show(lbl):
    u = uss()
    tr = tracemalloc.get_traced_memory()[0] / 2**20 if TRACE else 0.0
    print(
        f"{lbl:28} USS {u:6.2f} (+{u - last[0]:5.2f})  traced {tr:6.2f} (+{tr - last[1]:5.2f})",
        flush=True,
    )
    last[:] = [u, tr]


show("start")
import numpy

show("numpy")
import pydantic

show("pydantic")
from pydantic import BaseModel


class M(BaseModel):
    x: int


show("first model")
import protocol.models

show("protocol.models")
import swarmd.config

show("swarmd.config")
import agents.controller, agents.local_planner

show("agents")
import zenoh

show("zenoh")
import swarmd.recorder

show("swarmd.recorder")
from swarmd.daemon import Daemon

show("swarmd.daemon")
from pathlib import Path

cfg = swarmd.config.load_config(Path(sys.argv[1]))
show("load_config")
d = Daemon(cfg)
show("Daemon()")


def stop():
    time.sleep(float(sys.argv[2]))
    show("running")
    sys._debugmallocstats() if os.environ.get("STATS") else None
    os._exit(0)


threading.Thread(target=stop, daemon=True).start()
d.run() if hasattr(d, "run") else None
