# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""Extra stages: fsync done -> state handed to Zenoh; what the loop was doing when the event arrived."""

import glob, json, sys
import numpy as np

d = sys.argv[1]
bench = [json.loads(l) for f in glob.glob(f"{d}/bench-*.jsonl") for l in open(f) if l.strip()]
B = {r["e"]: r for r in bench if r["s"] == "bench"}
out = {
    "flush1->sent": [],
    "wait:in_tick": [],
    "wait:in_urgent": [],
    "wait:idle": [],
    "tick_len_when_arrived_in_tick": [],
}
for f in glob.glob(f"{d}/daemon-*.jsonl"):
    recs = [json.loads(l) for l in open(f) if l.strip()]
    for e, b in B.items():
        t_pub = b["t_pub"]
        arr = next((r for r in recs if r["s"] == "arrive" and r.get("e") == e), None)
        t0 = next((r for r in recs if r["s"] == "take0" and r.get("e") == e), None)
        f1 = next(
            (r for r in recs if r["s"] == "flush1" and e in r.get("es", []) and r["ok"]), None
        )
        if not (arr and t0 and f1):
            continue
        ss = next((r for r in recs if r["s"] == "state_sent" and r["t"] >= f1["t"]), None)
        if ss:
            out["flush1->sent"].append((ss["t"] - f1["t"]) / 1e6)
        # state of the loop at arrival
        state = "idle"
        tstart = None
        for r in recs:
            if r["t"] > arr["t"]:
                break
            if r["s"] == "tick0":
                state = "in_tick"
                tstart = r["t"]
            elif r["s"] == "tick1":
                state = "idle"
            elif r["s"] == "urgent0":
                state = "in_urgent"
            elif r["s"] == "urgent1":
                state = "idle"
        out["wait:" + state].append((t0["t"] - arr["t"]) / 1e6)
for k, v in out.items():
    if v:
        v = np.asarray(v)
        print(
            f"{k}: n {len(v)} p50/p90/p99/max {np.percentile(v, 50):.1f}/{np.percentile(v, 90):.1f}/{np.percentile(v, 99):.1f}/{v.max():.1f}"
        )
