# ruff: noqa
# Measurement script of notes/h-mem-round7.md (run with the venv python).
# python marginal.py MOD... : prepare_process, then the daemon's imports (swarmd.daemon,
# swarmd.config), then each MOD in turn: RSS / USS / anon after each (the marginal cost of a
# module a daemon might not need). A MOD written "call:EXPR" evaluates EXPR instead.
import importlib, sys
from swarmd.startup_env import prepare_process

prepare_process()
import swarmd.daemon, swarmd.config  # noqa

sys.path.insert(0, "/work/wt-mem/notes/h-mem-round4")
from imports import mem

prev = mem()
print(f"{'after swarmd.daemon':30} RSS {prev[0]:6.2f} USS {prev[1]:6.2f} mods {len(sys.modules)}")
for name in sys.argv[1:]:
    n0 = len(sys.modules)
    if name.startswith("call:"):
        eval(name[5:])
    else:
        importlib.import_module(name)
    cur = mem()
    print(
        f"{name:30} RSS +{cur[0] - prev[0]:5.2f} USS +{cur[1] - prev[1]:5.2f} anon +{cur[2] - prev[2]:5.2f} mods +{len(sys.modules) - n0}"
    )
    prev = cur
