# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""Tick phases (drain, fsync.., control step) wall ms, and where in the tick an event that waited arrived."""

import glob, json, sys
import numpy as np

d = sys.argv[1]
ph = {"tick": [], "drain": [], "drain1->ctl0": [], "ctl": [], "ctl1->tick1": []}
arrived_in = {"drain": [], "between": [], "ctl": [], "after_ctl": []}
for f in glob.glob(f"{d}/daemon-*.jsonl"):
    recs = [json.loads(l) for l in open(f) if l.strip()]
    cur = {}
    for r in recs:
        s = r["s"]
        if s in ("tick0", "drain0", "drain1", "ctl0", "ctl1", "tick1"):
            cur[s] = r["t"]
            if s == "tick1" and all(
                k in cur for k in ("tick0", "drain0", "drain1", "ctl0", "ctl1")
            ):
                ph["tick"].append((cur["tick1"] - cur["tick0"]) / 1e6)
                ph["drain"].append((cur["drain1"] - cur["drain0"]) / 1e6)
                ph["drain1->ctl0"].append((cur["ctl0"] - cur["drain1"]) / 1e6)
                ph["ctl"].append((cur["ctl1"] - cur["ctl0"]) / 1e6)
                ph["ctl1->tick1"].append((cur["tick1"] - cur["ctl1"]) / 1e6)
                cur = {}
        elif s == "arrive" and "tick0" in cur and "tick1" not in cur:
            where = (
                "drain"
                if "drain1" not in cur
                else "between"
                if "ctl0" not in cur
                else "ctl"
                if "ctl1" not in cur
                else "after_ctl"
            )
            arrived_in[where].append(1)
for k, v in ph.items():
    v = np.asarray(v)
    print(
        f"{k}: n {len(v)} p50/p90/p99 {np.percentile(v, 50):.1f}/{np.percentile(v, 90):.1f}/{np.percentile(v, 99):.1f}"
    )
print({k: len(v) for k, v in arrived_in.items()})
