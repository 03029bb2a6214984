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

from swarmd.startup_env import ENVIRONMENT, KEEP_HASHLIB_ENV, prepare_process

ROOT = Path(__file__).resolve().parents[2]


def test_a_fresh_process_gets_every_setting() -> None:
    env: dict[str, str] = {}
    modules: dict[str, object] = {}
    changed = prepare_process(env, modules)
    assert env == {name: value for name, (value, _) in ENVIRONMENT.items()}
    assert modules == {"_hashlib": None}
    assert len(changed) == len(ENVIRONMENT) + 1


def test_the_operators_environment_wins() -> None:
    env = {"OPENBLAS_NUM_THREADS": "4", "PYDANTIC_DISABLE_PLUGINS": "", KEEP_HASHLIB_ENV: "1"}
    modules: dict[str, object] = {}
    assert prepare_process(env, modules) == []
    assert env["OPENBLAS_NUM_THREADS"] == "4" and env["PYDANTIC_DISABLE_PLUGINS"] == ""
    assert modules == {}


def test_what_is_imported_already_is_left_alone() -> None:
    # numpy read OPENBLAS_NUM_THREADS when it loaded; hashlib holds OpenSSL's constructors.
    env: dict[str, str] = {}
    modules: dict[str, object] = {"numpy": object(), "hashlib": hashlib}
    prepare_process(env, modules)
    assert "OPENBLAS_NUM_THREADS" not in env
    assert "_hashlib" not in modules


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
