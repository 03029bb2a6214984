"""A fleet's daemons load compiled -OO modules from a cache of their own, as a robot does."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

import swarmd.daemon
from tools.sim import bytecode
from tools.sim.fleet import DaemonProcess


def test_the_cache_is_the_fleets_own_and_can_be_turned_off(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(bytecode.CACHE_ENV, str(tmp_path / "cache"))
    env = bytecode.bytecode_env()
    assert env == {"PYTHONPYCACHEPREFIX": str(tmp_path / "cache"), "PYTHONDONTWRITEBYTECODE": ""}
    monkeypatch.setenv(bytecode.CACHE_ENV, "")
    assert bytecode.cache_dir() is None and bytecode.bytecode_env() == {}
    assert not bytecode.warm()
    monkeypatch.delenv(bytecode.CACHE_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert bytecode.cache_dir() == tmp_path / "xdg" / "swarmd" / "pycache-OO"


def test_warm_compiles_the_daemons_modules_under_oo_into_the_cache_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    cache = tmp_path / "cache"
    monkeypatch.setenv(bytecode.CACHE_ENV, str(cache))
    monkeypatch.setenv("PYTHONDONTWRITEBYTECODE", "1")  # as this machine's environment
    assert bytecode.warm()
    daemon_source = Path(swarmd.daemon.__file__ or "").resolve()
    tag = sys.implementation.cache_tag
    compiled = cache / daemon_source.parent.relative_to("/") / f"daemon.{tag}.opt-2.pyc"
    assert compiled.is_file()
    numpy_files = list(cache.rglob(f"numpy/__init__.{tag}.opt-2.pyc"))
    assert numpy_files  # the libraries too, not only ours
    before = compiled.stat().st_mtime_ns
    assert bytecode.warm()  # once per process and cache: nothing is compiled again
    assert compiled.stat().st_mtime_ns == before


def test_a_fleets_daemon_starts_with_the_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv(bytecode.CACHE_ENV, str(tmp_path / "cache"))
    monkeypatch.setenv("PYTHONDONTWRITEBYTECODE", "1")
    probe = "import os; print(repr(os.environ.get('PYTHONPYCACHEPREFIX')), "
    probe += "repr(os.environ.get('PYTHONDONTWRITEBYTECODE')))"
    daemon = DaemonProcess(
        "r00",
        tmp_path / "r00.toml",
        tmp_path / "r00.log",
        command_prefix=(sys.executable, "-c", probe),  # in place of the daemon: its env
    )
    daemon.start()
    assert daemon.process is not None and daemon.process.wait(60) == 0
    assert daemon.log_path.read_text().split() == [repr(str(tmp_path / "cache")), "''"]


def test_a_cache_that_cannot_be_made_leaves_the_daemons_compiling_for_themselves(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv(bytecode.CACHE_ENV, str(blocker / "cache"))  # under a file: OSError
    assert not bytecode.warm()
    daemon = DaemonProcess(
        "r00",
        tmp_path / "r00.toml",
        tmp_path / "r00.log",
        command_prefix=(sys.executable, "-c", "import json; print(json.dumps(1))"),
    )
    daemon.start()  # a fleet still starts: only the cache is lost
    assert daemon.process is not None and daemon.process.wait(60) == 0
    assert daemon.log_path.read_text().strip() == "1"


def test_a_callers_own_cache_prefix_wins(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(bytecode.CACHE_ENV, str(tmp_path / "cache"))
    probe = "import os; print(os.environ['PYTHONPYCACHEPREFIX'])"
    daemon = DaemonProcess(
        "r00",
        tmp_path / "r00.toml",
        tmp_path / "r00.log",
        command_prefix=(sys.executable, "-c", probe),
    )
    daemon.start(extra_env={"PYTHONPYCACHEPREFIX": str(tmp_path / "mine")})
    assert daemon.process is not None and daemon.process.wait(60) == 0
    assert daemon.log_path.read_text().strip() == str(tmp_path / "mine")
