# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""Control-step wall time (ctl0 -> ctl1) per quarter of the events phase, all daemons."""

import glob, json, sys
import numpy as np

d = sys.argv[1]
bench = [json.loads(l) for f in glob.glob(f"{d}/bench-*.jsonl") for l in open(f) if l.strip()]
pubs = sorted(r["t_pub"] for r in bench if r["s"] == "bench")
edges = [pubs[0], pubs[25], pubs[50], pubs[75], pubs[-1] + 5 * 10**8]
per = [[] for _ in range(4)]
for f in glob.glob(f"{d}/daemon-*.jsonl"):
    t0 = None
    for l in open(f):
        r = json.loads(l)
        if r["s"] == "ctl0":
            t0 = r["t"]
        elif r["s"] == "ctl1" and t0:
            for q in range(4):
                if edges[q] <= t0 < edges[q + 1]:
                    per[q].append((r["t"] - t0) / 1e6)
            t0 = None
print(
    "ctl ms p50/p90 per quarter of the events:",
    " | ".join(f"{np.percentile(v, 50):.1f}/{np.percentile(v, 90):.1f}" for v in per),
)
