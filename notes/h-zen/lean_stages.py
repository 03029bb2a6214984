# ruff: noqa
# Measurement script of notes/h-zen.md (run with the venv python).
"""LEAN=plugins,hashlib,blas python lean_stages.py CONFIG [SECONDS]: one daemon in this
process with the named start-up cuts applied by hand before any import (to measure each
alone); smaps breakdown after imports, after Daemon() and while running (stages.py)."""

import os
import sys
import types

lean = set(filter(None, os.environ.get("LEAN", "").split(",")))
if "plugins" in lean:
    os.environ["PYDANTIC_DISABLE_PLUGINS"] = "__all__"
if "loader" in lean:
    stub = types.ModuleType("pydantic.plugin._loader")
    stub.get_plugins = lambda: ()
    sys.modules["pydantic.plugin._loader"] = stub
if "hashlib" in lean:
    sys.modules["_hashlib"] = None
if "blas" in lean:
    os.environ["OPENBLAS_NUM_THREADS"] = "1"
print("LEAN", sorted(lean), flush=True)
sys.argv = [sys.argv[0], *sys.argv[1:]]
here = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "h-mem-round4")
sys.path.insert(0, here)  # stages.py imports smaps from there
exec(compile(open(os.path.join(here, "stages.py")).read(), "stages.py", "exec"))
