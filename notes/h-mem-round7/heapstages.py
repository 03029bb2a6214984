# ruff: noqa
# Measurement script of notes/h-mem-round7.md (run with the venv python -OO, as the daemon runs).
# python -OO heapstages.py: glibc's heap in use (mallinfo2: the brk heap and thread arenas) and
# USS after each import stage of a daemon, to tell C/Rust heap growth from Python's arenas.
import ctypes, sys
from swarmd.startup_env import prepare_process

prepare_process()


class MI(ctypes.Structure):
    _fields_ = [
        (n, ctypes.c_size_t)
        for n in "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()
    ]


libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MI
sys.path.insert(0, "/work/wt-mem/notes/h-mem-round4")
from imports import mem

last = [0.0, 0.0]


def show(label):
    m = libc.mallinfo2()
    u = mem()[1]
    h = (m.uordblks + m.hblkhd) / 2**20
    print(
        f"{label:34} USS {u:6.2f} (+{u - last[0]:5.2f})  malloc in use {h:6.2f} (+{h - last[1]:5.2f})"
    )
    last[:] = [u, h]


show("start")
import numpy

show("numpy")
import pydantic, pydantic_core

show("pydantic")
from pydantic import BaseModel


class M(BaseModel):
    x: int


show("first model")
import protocol.models

show("protocol.models (10 models)")
import swarmd.config

show("swarmd.config (15 models)")
import swarmd.daemon, swarmd.cli

show("swarmd.daemon")
import swarmd.recorder.format as f

f.schemas()
show("recorder schemas")
import zenoh

show("zenoh")
s = zenoh.open(
    zenoh.Config.from_json5(
        '{"mode":"peer","scouting":{"multicast":{"enabled":false}},"transport":{"shared_memory":{"enabled":false}}}'
    )
)
show("zenoh session")
