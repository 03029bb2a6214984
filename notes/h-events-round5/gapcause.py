# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""Per event and daemon: phi_seen - store_seen (ms), and what the daemon did in between."""

import glob, json, sys, collections
import numpy as np

d = sys.argv[1]
bench = [json.loads(l) for f in glob.glob(f"{d}/bench-*.jsonl") for l in open(f) if l.strip()]
B = {r["e"]: r for r in bench if r["s"] == "bench"}
daemons = {}
for f in glob.glob(f"{d}/daemon-*.jsonl"):
    a = f.split("daemon-")[1].split("-")[0]
    daemons[a] = [json.loads(l) for l in open(f) if l.strip()]


def first(recs, stage, after, pred=lambda r: True):
    for r in recs:
        if r["s"] == stage and r["t"] >= after and pred(r):
            return r


gaps = collections.defaultdict(list)
allg = []
for e, b in B.items():
    t_pub = b["t_pub"]
    for a, recs in daemons.items():
        if a not in b["phi"] or a not in b["written"]:
            continue
        g = b["phi"][a] - b["written"][a]
        allg.append(g)
        t0 = first(recs, "take0", t_pub - 10**6, lambda r: r.get("e") == e)
        t1 = first(recs, "take1", t_pub - 10**6, lambda r: r.get("e") == e)
        if not (t0 and t1):
            continue
        rc = first(recs, "recompose1", t0["t"])
        f1 = first(recs, "flush1", t_pub - 10**6, lambda r: e in r["es"] and r["ok"])
        ss = (
            first(recs, "state_sent", rc["t"], lambda r: r.get("phi", -1) >= rc["phi"])
            if rc
            else None
        )
        if not (rc and ss and f1):
            continue
        tick_end = first(recs, "tick1", t0["t"])
        if rc["t"] > t1["t"] + 1e6:
            c = "recompose deferred to the tick"
        elif not t0["urgent"] and tick_end and ss["t"] >= tick_end["t"]:
            c = "drain's state held to the tick's end"
        elif ss["t"] >= f1["t"]:
            c = "state after the fsync"
        else:
            c = "state during the fsync"
        gaps[c].append(g)
q = lambda v: "/".join(f"{np.percentile(v, p):.1f}" for p in (50, 90, 99))
print(f"all: n {len(allg)} phi - store p50/p90/p99 {q(allg)}")
for c, v in sorted(gaps.items()):
    print(f"  {c}: n {len(v)} p50/p90/p99 {q(v)}, > 20 ms: {sum(x > 20 for x in v)}")
