# ruff: noqa
# Measurement script of notes/h-rss-round8.md (venv python; smaps.py from notes/h-mem-round7 copied to /tmp/hrss/scripts).
# python -OO blame.py CONFIG SECONDS: one daemon in-process with tracemalloc (30 frames) from
# the first import; after SECONDS, live traced memory attributed to the innermost frame in our
# tree (swarmd/agents/protocol: file:line) else to the innermost library package.
import tracemalloc, sys
from swarmd.startup_env import prepare_process

prepare_process()
tracemalloc.start(40)
import collections, os, signal, threading, time
from pathlib import Path
from swarmd.config import load_config
from swarmd.daemon import Daemon

d = Daemon(load_config(Path(sys.argv[1])))
secs = float(sys.argv[2])
OURS = ("/swarmd/", "/agents/", "/protocol/")


def pkg(fn):
    if "site-packages/" in fn:
        return fn.split("site-packages/")[1].split("/")[0]
    if "/python3.11/" in fn:
        return "stdlib:" + fn.split("/python3.11/")[1].split("/")[0]
    return fn


def watch():
    time.sleep(secs)
    snap = tracemalloc.take_snapshot()
    byfile = collections.Counter()
    byline = collections.Counter()
    bypkg = collections.Counter()
    for st in snap.traces:
        tb = st.traceback  # most recent first? tracemalloc: traceback[0] is most recent
        ours = next((f for f in reversed(tb) if any(o in f.filename for o in OURS)), None)
        if ours is not None:
            fn = ours.filename.split("/")[-2] + "/" + ours.filename.split("/")[-1]
            byfile[fn] += st.size
            byline[f"{fn}:{ours.lineno}"] += st.size
        else:
            # innermost frame that is not importlib
            f = next((f for f in reversed(tb) if "importlib" not in f.filename), tb[-1])
            bypkg[pkg(f.filename)] += st.size
    tot = sum(byfile.values()) + sum(bypkg.values())
    print(
        f"traced {tot / 1e6:.2f} MB; ours {sum(byfile.values()) / 1e6:.2f}; rest {sum(bypkg.values()) / 1e6:.2f}"
    )
    print("-- by our file")
    [print(f"  {v / 1e6:6.3f} {k}") for k, v in byfile.most_common(40)]
    print("-- by our line")
    [print(f"  {v / 1e6:6.3f} {k}") for k, v in byline.most_common(40)]
    print("-- not ours, by package")
    [print(f"  {v / 1e6:6.3f} {k}") for k, v in bypkg.most_common(25)]
    sys.stdout.flush()
    os.kill(os.getpid(), signal.SIGTERM)


d.install_signal_handlers()
threading.Thread(target=watch, daemon=True).start()
d.run()
os._exit(0)
