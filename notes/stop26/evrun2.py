# ruff: noqa  (a measurement script kept with its note, not part of the package)
import random, sys, json
from pathlib import Path
import tools.bench.bus_phases as bp

root = Path(sys.argv[1])
root.mkdir(parents=True, exist_ok=True)
orig = bp.track_event
per = []


def track(*a, **k):
    r = orig(*a, **k)
    per.append((a[2], a[4], r))
    return r


bp.track_event = track
r = bp.run_events(root, 8, 100, 10.0, random.Random(1))
a = r["all_daemons_ms"]
print(a["store_write"]["p99"], a["phi_state"]["p99"], r["tick_work_ms_p50"], r["host"])
rows = sorted(per, key=lambda x: -max(x[2][2].values(), default=0))[:4]
for eid, tpub, (w, v, phi) in rows:
    print(eid, tpub, {k: round(x) for k, x in phi.items()}, {k: round(x) for k, x in w.items()})
json.dump([(e, t, r) for e, t, r in per], open(root / "per.json", "w"))
