# ruff: noqa
# Measurement script of notes/h-mem-round7.md (run with the venv python -OO).
# python -OO arrays.py CONFIG SECONDS: one daemon in this process; after SECONDS running, the
# numpy arrays reachable from Python containers (their own data only), largest first, and
# glibc's heap in use.
import ctypes, gc, os, signal, sys, threading, time
from pathlib import Path
from swarmd.startup_env import prepare_process

prepare_process()
import numpy as np
from swarmd.config import load_config
from swarmd.daemon import Daemon


class MI(ctypes.Structure):
    _fields_ = [
        (n, ctypes.c_size_t)
        for n in "arena ordblks smblks hblks hblkhd usmblks fsmblks uordblks fordblks keepcost".split()
    ]


libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MI
d = Daemon(load_config(Path(sys.argv[1])))


def watch():
    time.sleep(float(sys.argv[2]))
    seen = {}
    for o in gc.get_objects():
        for r in gc.get_referents(o):
            if isinstance(r, np.ndarray) and r.base is None and id(r) not in seen:
                seen[id(r)] = (r.nbytes, r.shape, r.dtype, type(o).__name__)
    tot = sum(v[0] for v in seen.values())
    m = libc.mallinfo2()
    print(
        f"arrays owning data: {len(seen)}, {tot / 2**20:.2f} MB; malloc in use {(m.uordblks + m.hblkhd) / 2**20:.2f} MB (mmapped {m.hblkhd / 2**20:.2f})"
    )
    for v in sorted(seen.values(), key=lambda v: -v[0])[:15]:
        print(f"  {v[0] / 1024:8.1f} kB {v[1]} {v[2]} held by {v[3]}")
    os.kill(os.getpid(), signal.SIGTERM)


d.install_signal_handlers()
threading.Thread(target=watch, daemon=True).start()
d.run()
os._exit(0)
