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

An operator's own environment wins (the unit sets the same variables), and
``SWARMD_KEEP_OPENSSL_HASHLIB=1`` keeps `_hashlib`.

- **No docstrings** (`restart_without_docstrings`): ``swarmd run`` starts its interpreter
  again under ``python -OO`` (same executable, options and arguments, same PID), before
  anything else is imported. The docstrings of what a daemon imports (numpy's alone about
  1 MB of text, the standard library's 0.5, pydantic's 0.3) are then never loaded: -2.4 MB
  RSS per daemon at 16 (notes/h-mem-round7.md). It also drops ``assert`` statements (ours
  only narrow types for mypy) and the models' class docstrings from the recorder's JSON
  Schemas (their fields' descriptions stay). ``SWARMD_KEEP_DOCSTRINGS=1`` keeps them.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, MutableMapping, Sequence
from typing import Any

from swarmd import deferred_metadata

KEEP_HASHLIB_ENV = "SWARMD_KEEP_OPENSSL_HASHLIB"
KEEP_METADATA_ENV = "SWARMD_KEEP_IMPORTLIB_METADATA"
KEEP_DOCSTRINGS_ENV = "SWARMD_KEEP_DOCSTRINGS"
PROCESS_VARIABLES = (KEEP_HASHLIB_ENV, KEEP_METADATA_ENV, KEEP_DOCSTRINGS_ENV)
"""The ``SWARMD_`` variables read here, which are not config fields (`swarmd.config`)."""
NO_DOCSTRINGS = "-OO"
"""The interpreter option that leaves docstrings (and asserts) out of every compiled module."""
ENVIRONMENT = {
    "PYDANTIC_DISABLE_PLUGINS": ("__all__", "pydantic"),
    "OPENBLAS_NUM_THREADS": ("1", "numpy"),
}
"""Variable -> (value, the module that reads it at import: set only before that import)."""


def prepare_process(
    environ: MutableMapping[str, str] | None = None,
    modules: MutableMapping[str, Any] | None = None,
) -> list[str]:
    """Settle the daemon's process before its imports (see the module's doc); return what
    was changed, for the log (``NAME=value``, ``_hashlib blocked``, ``importlib.metadata
    deferred``).

    `environ` and `modules` default to the process's own (``os.environ``, ``sys.modules``).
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
    return changed


def without_docstrings_argv(
    orig_argv: Sequence[str], executable: str, optimize: int, environ: Mapping[str, str]
) -> list[str] | None:
    """The command line that starts this process again without docstrings (``-OO``), or
    None when it runs without them already (`optimize` is ``sys.flags.optimize``, 2 or
    more), the operator keeps them (``SWARMD_KEEP_DOCSTRINGS=1``), or the interpreter's own
    command line (`orig_argv`, ``sys.orig_argv``) or `executable` is unknown.

    The options and arguments after the interpreter's name are kept as they were
    (``-m swarmd.cli run ...``, or the ``swarmd`` script and its arguments).
    """
    if optimize >= 2 or environ.get(KEEP_DOCSTRINGS_ENV) == "1":
        return None
    if not executable or len(orig_argv) < 2:
        return None
    return [executable, NO_DOCSTRINGS, *orig_argv[1:]]


def restart_without_docstrings() -> None:
    """Replace this process (same PID) by the same command under ``python -OO``, unless
    `without_docstrings_argv` says there is no need; returns only then.

    Call it first thing, from the command line's entry point only: what this process has
    imported or started (threads, open files but the standard ones) is not carried over.

    Raises:
        OSError: the interpreter could not be started again (``os.execv``).
    """
    argv = without_docstrings_argv(sys.orig_argv, sys.executable, sys.flags.optimize, os.environ)
    if argv is None:
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(argv[0], argv)
