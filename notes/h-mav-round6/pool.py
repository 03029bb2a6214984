# ruff: noqa: SIM115  (a throw-away diagnostic of round 6)
"""Pool the bench's JSON lines of several replica sets: geometric means and pair shares.

python notes/h-mav-round6/pool.py /tmp/hmav/pp10.txt /tmp/hmav/pp10_815.txt
"""

import json
import math
import sys

rows = [json.loads(line) for f in sys.argv[1:] for line in open(f) if line.startswith('{"')]
for kind in ("ticks", "late"):
    logs = [math.log(r[f"E_over_oracle_{kind}"]) for r in rows]
    print(f"{kind} {math.exp(sum(logs) / len(logs)):.3f} (n={len(rows)})")
pairs = sum(r["close_pairs"] for r in rows) / len(rows)
oracle = sum(r["oracle_close_pairs"] for r in rows) / len(rows)
print(f"close pairs {pairs:.3f}, the oracle's {oracle:.3f}")
