"""Two bench fleets side by side, base (A) and branch (B), each from its own tree.

    python notes/h-rx/ab.py DAEMONS SECONDS BASE_TREE BRANCH_TREE

Each fleet runs `tools.bench.bus_phases.run_load(..., watch=False)` in a process started
from /tmp with PYTHONSAFEPATH=1 PYTHONPATH=<tree> (the daemons inherit it). Prints per fleet
the mean CPU % of a core per daemon, CPU ms per tick worked, overruns, messages in per second,
and the 1-minute load at both ends.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

CHILD = r"""
import json, os, sys, tempfile
from pathlib import Path
from tools.bench.bus_phases import run_load
load0 = os.getloadavg()[0]
with tempfile.TemporaryDirectory() as root:
    daemons, seconds = int(sys.argv[1]), float(sys.argv[2])
    out = run_load(Path(root), daemons, seconds, watch=False, ready_timeout=240.0)
out["load"] = [load0, os.getloadavg()[0]]
print("RESULT " + json.dumps(out, default=str))
"""


def summary(name: str, out: dict) -> str:
    agents = out.get("per_agent") or out.get("agents") or {}
    rows = list(agents.values())

    def mean(key: str) -> float:
        vals = [r[key] for r in rows if r.get(key) is not None]
        return sum(vals) / len(vals) if vals else float("nan")

    return (
        f"{name}: {len(rows)} daemons, cpu {mean('cpu_pct'):.2f} % of a core, "
        f"{mean('cpu_ms_per_tick'):.3f} ms/tick worked, overruns {mean('overrun_pct'):.2f} %, "
        f"in {mean('received_hz'):.1f} msg/s, rss {mean('rss_mb'):.1f} MB, "
        f"load {out['load'][0]:.1f} -> {out['load'][1]:.1f}"
    )


def main() -> None:
    daemons, seconds, base, branch = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4]
    procs = {}
    for name, tree in (("A base", base), ("B branch", branch)):
        env = dict(os.environ, PYTHONSAFEPATH="1", PYTHONPATH=tree)
        procs[name] = subprocess.Popen(
            [sys.executable, "-c", CHILD, daemons, seconds],
            cwd=tempfile.gettempdir(),
            env=env,
            stdout=subprocess.PIPE,
            text=True,
        )
    for name, proc in procs.items():
        stdout, _ = proc.communicate()
        line = next((x for x in stdout.splitlines() if x.startswith("RESULT ")), None)
        if line is None:
            print(f"{name}: no result (exit {proc.returncode})")
            continue
        print(summary(name, json.loads(line[7:])))


if __name__ == "__main__":
    main()
