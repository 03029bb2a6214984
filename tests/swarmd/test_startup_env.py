"""The daemon's process before its imports (`swarmd.startup_env`): what it sets, what it
leaves to the operator, and that hashlib without OpenSSL gives the same digests."""

from __future__ import annotations

import hashlib
import hmac
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from swarmd import deferred_metadata
from swarmd.startup_env import (
    ENVIRONMENT,
    KEEP_DOCSTRINGS_ENV,
    KEEP_HASHLIB_ENV,
    KEEP_METADATA_ENV,
    prepare_process,
    without_docstrings_argv,
)

ROOT = Path(__file__).resolve().parents[2]


def test_a_fresh_process_gets_every_setting() -> None:
    env: dict[str, str] = {}
    modules: dict[str, object] = {}
    changed = prepare_process(env, modules)
    assert env == {name: value for name, (value, _) in ENVIRONMENT.items()}
    assert modules.pop("_hashlib", "absent") is None
    assert isinstance(modules.pop("importlib.metadata"), deferred_metadata.DeferredMetadata)
    assert modules == {}
    assert len(changed) == len(ENVIRONMENT) + 2


def test_the_operators_environment_wins() -> None:
    env = {
        "OPENBLAS_NUM_THREADS": "4",
        "PYDANTIC_DISABLE_PLUGINS": "",
        KEEP_HASHLIB_ENV: "1",
        KEEP_METADATA_ENV: "1",
    }
    modules: dict[str, object] = {}
    assert prepare_process(env, modules) == []
    assert env["OPENBLAS_NUM_THREADS"] == "4" and env["PYDANTIC_DISABLE_PLUGINS"] == ""
    assert modules == {}


def test_what_is_imported_already_is_left_alone() -> None:
    # numpy read OPENBLAS_NUM_THREADS when it loaded; hashlib holds OpenSSL's constructors.
    env: dict[str, str] = {}
    real_metadata = object()
    modules: dict[str, object] = {
        "numpy": object(),
        "hashlib": hashlib,
        "importlib.metadata": real_metadata,
    }
    prepare_process(env, modules)
    assert "OPENBLAS_NUM_THREADS" not in env
    assert "_hashlib" not in modules
    assert modules["importlib.metadata"] is real_metadata


PROBE = """
import json, sys
from swarmd.startup_env import prepare_process
prepare_process()
import hashlib, hmac, secrets
import pydantic, numpy
with open("/proc/self/maps") as f:
    crypto = [line for line in f if "libcrypto" in line]
print(json.dumps({
    "sha256": hashlib.sha256(b"swarm").hexdigest(),
    "blake2b": hashlib.blake2b(b"swarm", digest_size=8).hexdigest(),
    "hmac": hmac.new(b"k", b"swarm", "sha256").hexdigest(),
    "equal": hmac.compare_digest(b"ab", b"ab") and not hmac.compare_digest(b"ab", b"ac"),
    "token": len(secrets.token_hex(8)),
    "crypto": crypto,
}))
"""


def test_hashlib_without_openssl_gives_the_same_digests() -> None:
    env = {k: v for k, v in os.environ.items() if k != KEEP_HASHLIB_ENV}
    out = subprocess.run(
        [sys.executable, "-c", PROBE], cwd=ROOT, env=env, capture_output=True, text=True, check=True
    )
    got = json.loads(out.stdout)
    assert got["crypto"] == []  # libcrypto never mapped
    assert got["sha256"] == hashlib.sha256(b"swarm").hexdigest()  # OpenSSL's, in this process
    assert got["blake2b"] == hashlib.blake2b(b"swarm", digest_size=8).hexdigest()
    assert got["hmac"] == hmac.new(b"k", b"swarm", "sha256").hexdigest()
    assert got["equal"] is True
    assert got["token"] == 16


METADATA_PROBE = """
import importlib, json, sys
from swarmd.startup_env import prepare_process
prepare_process()
import mcap.writer
import pydantic
from pydantic import BaseModel

class M(BaseModel):
    x: int

M(x=1)
at_start = sorted(m for m in sys.modules if m.split(".")[0] in ("email", "zipfile", "csv"))
stand_in = type(sys.modules["importlib.metadata"]).__name__
import importlib.metadata
from importlib.metadata import distribution
print(json.dumps({
    "at_start": at_start,
    "stand_in": stand_in,
    "mcap": mcap.writer.__version__,
    "pydantic": distribution("pydantic").version,
    "entry_points": len(importlib.metadata.entry_points(group="console_scripts")) > 0,
    "real_after": type(sys.modules["importlib.metadata"]).__name__,
    "package_attribute_is_real": importlib.metadata is sys.modules["importlib.metadata"],
}))
"""


def test_importlib_metadata_loads_only_when_asked_more_than_a_version() -> None:
    import importlib.metadata

    env = {k: v for k, v in os.environ.items() if k != KEEP_METADATA_ENV}
    out = subprocess.run(
        [sys.executable, "-c", METADATA_PROBE],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    got = json.loads(out.stdout)
    assert got["at_start"] == []  # mcap and a pydantic model without email, zipfile, csv
    assert got["stand_in"] == "DeferredMetadata"
    assert got["mcap"] == importlib.metadata.version("mcap")  # what mcap writes in its files
    # Anything more loads the real module, which then answers every later import.
    assert got["pydantic"] == importlib.metadata.version("pydantic")
    assert got["entry_points"] is True
    assert got["real_after"] == "module"
    assert got["package_attribute_is_real"] is True


def test_the_stand_ins_version_is_the_real_modules_for_every_installed_distribution() -> None:
    import importlib.metadata

    names = {d.metadata["Name"] for d in importlib.metadata.distributions()}
    assert {"mcap", "pydantic", "numpy", "eclipse-zenoh"} <= names
    for name in sorted(names):
        assert deferred_metadata.version(name) == importlib.metadata.version(name), name
    # The venv's own .dist-info directories are read without the real module.
    assert deferred_metadata.version_from_dist_info("mcap") == importlib.metadata.version("mcap")
    assert deferred_metadata.version("Eclipse_Zenoh") == importlib.metadata.version("eclipse-zenoh")


def test_the_stand_in_raises_its_own_not_found_error_for_a_missing_distribution() -> None:
    missing = "no-such-distribution-swarmd-test"
    with pytest.raises(deferred_metadata.PackageNotFoundError) as raised:
        deferred_metadata.version(missing)
    assert raised.value.name == missing
    assert missing in str(raised.value)


def test_the_daemon_starts_again_under_oo_with_its_own_command_line() -> None:
    python = "/opt/swarmd/venv/bin/python"
    as_module = [python, "-X", "faulthandler", "-m", "swarmd.cli", "run", "-c", "r1.toml"]
    assert without_docstrings_argv(as_module, python, 0, {}) == [
        python,
        "-OO",
        "-X",
        "faulthandler",
        "-m",
        "swarmd.cli",
        "run",
        "-c",
        "r1.toml",
    ]
    script = [python, "/opt/swarmd/venv/bin/swarmd", "run", "--config", "r1.toml"]
    assert without_docstrings_argv(script, python, 1, {KEEP_DOCSTRINGS_ENV: "0"}) == [
        python,
        "-OO",
        *script[1:],
    ]


def test_no_new_start_when_docstrings_are_off_or_kept() -> None:
    python = "/usr/bin/python3"
    argv = [python, "-m", "swarmd.cli", "run", "-c", "r1.toml"]
    assert without_docstrings_argv(argv, python, 2, {}) is None  # under -OO already
    assert without_docstrings_argv(argv, python, 0, {KEEP_DOCSTRINGS_ENV: "1"}) is None
    assert without_docstrings_argv(argv, "", 0, {}) is None  # no known interpreter
    assert without_docstrings_argv([python], python, 0, {}) is None


def test_a_program_restarted_without_docstrings_runs_under_oo() -> None:
    code = (
        "import sys\n"
        "from swarmd.startup_env import restart_without_docstrings\n"
        "restart_without_docstrings()\n"
        "def f():\n"
        "    'a docstring'\n"
        "print(sys.flags.optimize, f.__doc__, sys.argv[1:])\n"
    )
    env = {k: v for k, v in os.environ.items() if k != KEEP_DOCSTRINGS_ENV}
    out = subprocess.run(
        [sys.executable, "-c", code, "run", "x"],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        check=True,
        timeout=120,
    ).stdout
    assert out.split("\n")[0] == "2 None ['run', 'x']"
