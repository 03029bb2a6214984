# ruff: noqa  (a throw-away diagnostic of round 7)
"""Replica seeds with starts moved 0.5 m (repeat 1, jitter 0.01): gain 1.6 against the default."""

import json
import sys
from pathlib import Path

from tools.bench import ground_mavlink as gm

seeds = [int(s) for s in sys.argv[1].split(",")]
options = json.loads(sys.argv[2]) if len(sys.argv) > 2 else None
res = []
for seed in seeds:
    r = gm.run(seed, 3, 120.0, "replica", Path("/tmp/hmav7/rep1"), 1, 0.01, None, options)
    print(json.dumps(r), flush=True)
    res.append(r)
for kind in ("ticks", "late"):
    m, lo, hi = gm.geometric_mean_ci([float(r[f"E_over_oracle_{kind}"]) for r in res])
    print(f"{options}: {kind} {m:.2f} [{lo:.2f}, {hi:.2f}] n={len(res)}")
print(
    "close pairs",
    sum(r["close_pairs"] for r in res) / len(res),
    "oracle",
    sum(r["oracle_close_pairs"] for r in res) / len(res),
)
