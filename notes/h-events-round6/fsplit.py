# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""Split the flush stage: flush0 -> written (open+write) -> flush1 (fsync + GIL back)."""

import glob, json, sys
import numpy as np

d = sys.argv[1]
pre, post = [], []
for f in glob.glob(f"{d}/daemon-*.jsonl"):
    recs = [json.loads(l) for l in open(f) if l.strip()]
    f0 = None
    w = None
    for r in recs:
        if r["s"] == "flush0":
            f0 = r["t"]
            w = None
        elif r["s"] == "written" and f0:
            w = r["t"]
        elif r["s"] == "flush1" and f0 and w:
            pre.append((w - f0) / 1e6)
            post.append((r["t"] - w) / 1e6)
            f0 = None
for k, v in (("open+write", pre), ("fsync+GIL", post)):
    v = np.asarray(v)
    print(
        f"{k}: n {len(v)} p50/p90/p99 {np.percentile(v, 50):.2f}/{np.percentile(v, 90):.2f}/{np.percentile(v, 99):.2f}"
    )
