"""The tools' one Zenoh session opener: the receive runtime is prepared before the first
session (`swarmd.zenoh_runtime`), and no tool opens a session another way."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

from swarmd import zenoh_runtime

ROOT = Path(__file__).resolve().parents[2]
OPEN_AND_REPORT = """
import os
from tools.zenoh_session import open_zenoh
session = open_zenoh({
    "mode": "peer",
    "listen": {"endpoints": ["tcp/127.0.0.1:0"]},
    "scouting": {"multicast": {"enabled": False}},
})
print(os.environ.get("ZENOH_RUNTIME"))
session.close()
"""
# The partition probe compares Zenoh's own runtime with prepared ones: it sets the
# environment of each node itself (`node_environment`), so it must open sessions directly.
DIRECT_OPENERS = {"tools/zenoh_session.py", "tools/partition/zenoh_probe.py"}


def test_the_first_session_of_a_tool_gets_the_prepared_runtime() -> None:
    env = {k: v for k, v in os.environ.items() if k != zenoh_runtime.ENV}
    done = subprocess.run(
        [sys.executable, "-c", OPEN_AND_REPORT],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    expected = zenoh_runtime.runtime_spec(zenoh_runtime.DEFAULT_RX_THREADS)
    assert done.stdout.strip() == expected


def test_no_tool_opens_a_zenoh_session_but_through_the_opener() -> None:
    direct = {
        str(path.relative_to(ROOT))
        for path in (ROOT / "tools").rglob("*.py")
        if re.search(r"\bzenoh\.open\(", path.read_text())
    }
    assert direct <= DIRECT_OPENERS, sorted(direct - DIRECT_OPENERS)
