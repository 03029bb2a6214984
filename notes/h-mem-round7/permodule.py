# ruff: noqa
# Measurement script of notes/h-mem-round7.md (run with the venv python -OO, as the daemon runs).
# python -OO permodule.py IMPORTTIME.txt: imports the modules of a daemon's `-X importtime` log in
# the order they finished loading (children first), so each import adds one module; prints
# the USS each added, largest first, and the sum by package.
import collections, importlib, sys
from swarmd.startup_env import prepare_process

prepare_process()
sys.path.insert(0, "/work/wt-mem/notes/h-mem-round4")
from imports import mem

names = []
for line in open(sys.argv[1]):
    if line.startswith("import time:") and "|" in line:
        n = line.rsplit("|", 1)[1].strip()
        if n != "imported package":
            names.append(n)
cost = {}
prev = mem()[1]
for n in names:
    if n in sys.modules:
        continue
    try:
        importlib.import_module(n)
    except Exception as e:
        continue
    cur = mem()[1]
    cost[n] = cur - prev
    prev = cur
top = collections.Counter()
for n, c in cost.items():
    top[n.split(".")[0]] += c
print("by package:", ", ".join(f"{k} {v:.2f}" for k, v in top.most_common(25)))
for n, c in sorted(cost.items(), key=lambda kv: -kv[1])[:45]:
    print(f"  {c:6.2f} {n}")
