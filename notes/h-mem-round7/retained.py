# ruff: noqa
# Measurement script of notes/h-mem-round7.md (run with the venv python, -OO as the daemon).
# python -OO retained.py: after the daemon's imports, what clearing each of these caches
# returns (USS before/after, and gc), to see what start-up leaves behind.
import gc, sys
from swarmd.startup_env import prepare_process

prepare_process()
import swarmd.daemon, swarmd.config, swarmd.cli, swarmd.recorder.format as fmt  # noqa

fmt.schemas()
sys.path.insert(0, "/work/wt-mem/notes/h-mem-round4")
from imports import mem
import typing, re, functools


def step(label, fn):
    before = mem()
    fn()
    gc.collect()
    after = mem()
    print(f"{label:40} USS {before[1]:6.2f} -> {after[1]:6.2f} ({after[1] - before[1]:+.2f})")


step("gc.collect", lambda: None)
step("typing caches (typing._cleanups)", lambda: [f() for f in typing._cleanups])
step("re.purge", re.purge)
from pydantic import BaseModel


def models():
    seen, todo = set(), [BaseModel]
    while todo:
        c = todo.pop()
        for s in c.__subclasses__():
            if s not in seen:
                seen.add(s)
                todo.append(s)
    return seen


def size(o, seen):
    if id(o) in seen:
        return 0
    seen.add(id(o))
    n = sys.getsizeof(o)
    if isinstance(o, dict):
        for k, v in o.items():
            n += size(k, seen) + size(v, seen)
    elif isinstance(o, (list, tuple, set, frozenset)):
        for v in o:
            n += size(v, seen)
    return n


ms = models()
seen = set()
print(
    "pydantic models",
    len(ms),
    "core schema dicts",
    sum(size(m.__dict__.get("__pydantic_core_schema__"), seen) for m in ms) / 2**20,
    "MB",
)
