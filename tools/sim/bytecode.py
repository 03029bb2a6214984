"""Compiled ``-OO`` modules for the daemons a fleet starts, as an installed robot has them.

`swarmd run` starts itself again under ``python -OO`` (`swarmd.startup_env`), and
`deploy/install.sh` compiles the robot's venv under ``-OO``, so a robot's daemon loads
compiled modules. A development venv (`pip install -e`) holds only the plain bytecode, and
where ``PYTHONDONTWRITEBYTECODE`` is set (this machine's environment sets it) none is ever
written: every daemon a fleet started compiled numpy, pydantic and ours from source, each
time: importing a daemon's modules took 0.95 s of CPU against 0.52 s compiled, and the
compiler's freed memory stayed in the heap (`notes/h-rss-round8.md`: 60.01 MB per daemon at
16 against 58.62 with compiled modules, the same code). Benches measured a daemon no robot
runs.

A fleet's daemons therefore keep their bytecode under a cache prefix of their own
(``PYTHONPYCACHEPREFIX``: never in the tree or the venv), write it there, and `warm` fills
it once per process before the first daemon starts. Python checks each cached file against
its source's size and mtime, so an edited module is compiled again, as without a cache.
"""

from __future__ import annotations

import os
import subprocess
import sys
import threading
from pathlib import Path

__all__ = ["CACHE_ENV", "bytecode_env", "cache_dir", "warm"]

CACHE_ENV = "SWARMD_FLEET_PYCACHE"
"""Where the fleets' bytecode goes (default: ``$XDG_CACHE_HOME/swarmd/pycache-OO``, else
``~/.cache/...``); an empty value turns the cache off (the daemons compile as before)."""

WARM_TIMEOUT_S = 300.0
"""Compiling a daemon's imports from nothing takes a few seconds; a stuck compile must not
hold a fleet forever (its daemons then compile for themselves)."""

_DAEMON_IMPORTS = "import swarmd.cli, swarmd.daemon, swarmd.recorder"
"""What a running daemon imports, near enough: the rest compiles at its first use."""

_warmed: set[str] = set()
_lock = threading.Lock()


def cache_dir() -> Path | None:
    """The cache prefix for the fleets' daemons, or None when `CACHE_ENV` is set empty."""
    chosen = os.environ.get(CACHE_ENV)
    if chosen is not None:
        return Path(chosen) if chosen else None
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "swarmd" / "pycache-OO"


def bytecode_env() -> dict[str, str]:
    """The environment a fleet's daemon starts with to read and write its compiled modules
    under `cache_dir` (empty when the cache is off)."""
    cache = cache_dir()
    if cache is None:
        return {}
    # An empty PYTHONDONTWRITEBYTECODE counts as unset: the daemon writes, to the prefix only.
    return {"PYTHONPYCACHEPREFIX": str(cache), "PYTHONDONTWRITEBYTECODE": ""}


def warm() -> bool:
    """Compile a daemon's imports under ``-OO`` into `cache_dir`, once per process (later
    calls return at once); whether the cache is on and the compile ran without error. A
    failure only means the daemons compile for themselves, as without the cache."""
    env = bytecode_env()
    if not env:
        return False
    key = env["PYTHONPYCACHEPREFIX"]
    with _lock:
        if key in _warmed:
            return True
        _warmed.add(key)
        try:
            Path(key).mkdir(parents=True, exist_ok=True)
            done = subprocess.run(
                [sys.executable, "-OO", "-c", _DAEMON_IMPORTS],
                env=dict(os.environ, **env),
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
                timeout=WARM_TIMEOUT_S,
                check=False,
            )
        except (OSError, subprocess.TimeoutExpired):
            return False
        return done.returncode == 0
