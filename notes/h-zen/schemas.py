# ruff: noqa
# Measurement script of notes/h-zen.md (run with the venv python).
"""python schemas.py CONFIG: build a Daemon (no run); the pydantic models it built, and what
their kept core schemas (Python dicts) hold: RSS/USS before and after dropping them."""

import gc
import sys
from pathlib import Path

from swarmd.startup_env import prepare_process

prepare_process()
from swarmd.config import load_config
from swarmd.daemon import Daemon

sys.path.insert(0, str(Path(__file__).parent))
from imports import mem

d = Daemon(load_config(Path(sys.argv[1])))
from pydantic import BaseModel

seen, todo = set(), [BaseModel]
while todo:
    for s in todo.pop().__subclasses__():
        if s not in seen:
            seen.add(s)
            todo.append(s)
gc.collect()
print("models", len(seen), "mem (RSS, USS, anon)", mem())
import tracemalloc

n = 0
for c in seen:
    if "__pydantic_core_schema__" in c.__dict__:
        n += 1
        try:
            delattr(c, "__pydantic_core_schema__")
        except Exception as e:
            print(c, e)
gc.collect()
print("dropped", n, "core schemas: mem", mem())
