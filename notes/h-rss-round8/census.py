# ruff: noqa
# Measurement script of notes/h-rss-round8.md (venv python; smaps.py from notes/h-mem-round7 copied to /tmp/hrss/scripts).
# python -OO census.py CONFIG SECONDS: one daemon in-process; after SECONDS, objects by type
# (gc-tracked plus code objects, strings and bytes reachable from them), sizes by sys.getsizeof.
import sys
from swarmd.startup_env import prepare_process

prepare_process()
import collections, gc, os, signal, threading, time, types
from pathlib import Path
from swarmd.config import load_config
from swarmd.daemon import Daemon

d = Daemon(load_config(Path(sys.argv[1])))
secs = float(sys.argv[2])


def watch():
    time.sleep(secs)
    seen = set()
    size = collections.Counter()
    count = collections.Counter()
    bymod = collections.Counter()
    todo = list(gc.get_objects())
    while todo:
        o = todo.pop()
        if id(o) in seen:
            continue
        seen.add(id(o))
        t = type(o).__name__
        s = sys.getsizeof(o)
        size[t] += s
        count[t] += 1
        if isinstance(o, types.CodeType):
            for x in (
                o.co_code,
                o.co_linetable,
                o.co_exceptiontable,
                o.co_consts,
                o.co_names,
                o.co_varnames,
                o.co_qualname,
                o.co_filename,
                o.co_name,
            ):
                todo.append(x)
            fn = o.co_filename
            key = (
                fn.split("site-packages/")[-1].split("/")[0]
                if "site-packages" in fn
                else ("stdlib" if "python3.11" in fn else fn.split("/")[-2] if "/" in fn else fn)
            )
            bymod[key] += s + len(o.co_code) + len(o.co_linetable)
        elif isinstance(o, types.FunctionType):
            todo.append(o.__code__)
        elif isinstance(o, (tuple, list)):
            todo.extend(x for x in o if isinstance(x, (str, bytes, int, float, types.CodeType)))
        elif isinstance(o, dict):
            todo.extend(x for x in o.keys() if isinstance(x, (str, bytes)))
            todo.extend(
                x for x in o.values() if isinstance(x, (str, bytes, int, float, types.CodeType))
            )
    tot = sum(size.values())
    print(f"census {tot / 1e6:.2f} MB in {len(seen)} objects")
    for t, s in size.most_common(30):
        print(f"  {s / 1e6:6.3f} MB {count[t]:7d} {t}")
    print("code (incl. bytecode+linetable) by origin:")
    for t, s in bymod.most_common(15):
        print(f"  {s / 1e6:6.3f} {t}")
    sys.stdout.flush()
    os.kill(os.getpid(), signal.SIGTERM)


d.install_signal_handlers()
threading.Thread(target=watch, daemon=True).start()
d.run()
os._exit(0)
