"""What the daemon's process settles before it imports numpy, pydantic or hashlib.

Each item was measured on a running daemon (notes/h-zen.md, `notes/h-zen/lean_stages.py`
and `probe.py`); each leaves what the daemon computes unchanged:

- **No OpenSSL behind hashlib.** `pydantic.types` imports `secrets`, which imports `hmac`,
  which imports `_hashlib`: that maps libcrypto (3.3-3.6 MB of RSS per daemon, 0.4 MB of it
  private relocations) for nothing the daemon needs. The daemon hashes with sha256 and
  blake2b only, which CPython also builds in (`_sha256`, `_blake2`): the same digests, bit
  for bit. Blocking `_hashlib` makes `hashlib` and `hmac` use those. A process that
  imported `_hashlib` already keeps it (blocking it then buys nothing). `cryptography`,
  which the signing daemon loads, carries its own OpenSSL and does not use `_hashlib`.
- **pydantic's plugins off** (``PYDANTIC_DISABLE_PLUGINS=__all__``): the first model a
  process builds otherwise scans every installed distribution's entry points for pydantic
  plugins; a robot runs none.
- **One OpenBLAS thread** (``OPENBLAS_NUM_THREADS=1``): the daemon's matrices are a few
  dozen elements; OpenBLAS's worker threads (one per core) only wake up and spin. It is
  read when numpy loads OpenBLAS, so it is set only if numpy is not imported yet.

- **importlib.metadata deferred** (`swarmd.deferred_metadata`): `mcap.writer` asks it for
  one version and pydantic imports a function it does not call with plugins off; the real
  module (email, zipfile, csv, importlib.resources: about 35 modules) loads only when
  something asks more than a ``.dist-info`` version. ``SWARMD_KEEP_IMPORTLIB_METADATA=1``
  imports the real one.

- **Fixed malloc thresholds** (``MALLOC_MMAP_THRESHOLD_`` and ``MALLOC_TRIM_THRESHOLD_`` at
  128 KiB, glibc's starting values, through ``mallopt``): glibc otherwise raises both after
  the first large free (up to 32 MiB), so large short-lived buffers come from the heap
  and the freed top is kept. Fixed, they go back to the system: -0.7 to -1.0 MB of RSS per
  daemon at 16, no CPU seen (notes/h-proc.md). glibc reads the variables at start, so the
  unit sets them too; the daemon calls ``mallopt`` when they are unset.

An operator's own environment wins (the unit sets the same variables), and
``SWARMD_KEEP_OPENSSL_HASHLIB=1`` keeps `_hashlib`.
"""

from __future__ import annotations

import ctypes
import os
import sys
from collections.abc import Callable, Mapping, MutableMapping
from typing import Any

from swarmd import deferred_metadata

KEEP_HASHLIB_ENV = "SWARMD_KEEP_OPENSSL_HASHLIB"
KEEP_METADATA_ENV = "SWARMD_KEEP_IMPORTLIB_METADATA"
ENVIRONMENT = {
    "PYDANTIC_DISABLE_PLUGINS": ("__all__", "pydantic"),
    "OPENBLAS_NUM_THREADS": ("1", "numpy"),
}
"""Variable -> (value, the module that reads it at import: set only before that import)."""
MALLOC_THRESHOLDS = {
    "MALLOC_MMAP_THRESHOLD_": (-3, 128 * 1024, "glibc.malloc.mmap_threshold"),
    "MALLOC_TRIM_THRESHOLD_": (-1, 128 * 1024, "glibc.malloc.trim_threshold"),
}
"""glibc's variable -> (its mallopt parameter, malloc.h's M_*; the value; its tunable's name
in ``GLIBC_TUNABLES``)."""

Mallopt = Callable[[int, int], int]


def libc_mallopt() -> Mallopt | None:
    """glibc's ``mallopt`` in this process, None where malloc is not glibc's (musl)."""
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return None
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return mallopt


def fix_malloc_thresholds(environ: Mapping[str, str], mallopt: Mallopt | None) -> list[str]:
    """Set each of `MALLOC_THRESHOLDS` through `mallopt` unless the environment set it
    (glibc read it at start); return what was set (``NAME=value``). A value glibc refuses
    (``mallopt`` returns 0) is left out: the daemon runs as well without it.
    """
    if mallopt is None:
        return []
    tunables = environ.get("GLIBC_TUNABLES", "")
    changed = []
    for name, (parameter, value, tunable) in MALLOC_THRESHOLDS.items():
        if name in environ or tunable in tunables:
            continue
        if mallopt(parameter, value) == 1:
            changed.append(f"{name}={value}")
    return changed


def prepare_process(
    environ: MutableMapping[str, str] | None = None,
    modules: MutableMapping[str, Any] | None = None,
    mallopt: Mallopt | None = None,
) -> list[str]:
    """Settle the daemon's process before its imports (see the module's doc); return what
    was changed, for the log (``NAME=value``, ``_hashlib blocked``, ``importlib.metadata
    deferred``).

    `environ`, `modules` and `mallopt` default to the process's own (``os.environ``,
    ``sys.modules``, `libc_mallopt`).
    """
    env: MutableMapping[str, str] = os.environ if environ is None else environ
    mods: MutableMapping[str, Any] = sys.modules if modules is None else modules
    changed = []
    for name, (value, reader) in ENVIRONMENT.items():
        if name not in env and reader not in mods:
            env[name] = value
            changed.append(f"{name}={value}")
    if env.get(KEEP_HASHLIB_ENV) != "1" and "_hashlib" not in mods and "hashlib" not in mods:
        # `import _hashlib` now raises ImportError: hashlib and hmac fall back to CPython's
        # built-in sha256/blake2b (the same digests).
        mods["_hashlib"] = None
        changed.append("_hashlib blocked")
    if env.get(KEEP_METADATA_ENV) != "1" and deferred_metadata.install(
        None if modules is None else mods
    ):
        changed.append("importlib.metadata deferred")
    changed += fix_malloc_thresholds(env, libc_mallopt() if mallopt is None else mallopt)
    return changed
