# ruff: noqa
"""Per event: the all-daemon max store and phi, and at the daemon that set the phi max, why."""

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


cause = collections.Counter()
rows = []
for e, b in B.items():
    if len(b["phi"]) < len(daemons) or len(b["written"]) < len(daemons):
        continue
    t_pub = b["t_pub"]
    ms = lambda t: (t - t_pub) / 1e6
    smax = max(b["written"].values())
    a = max(b["phi"], key=b["phi"].get)
    pmax = b["phi"][a]
    recs = daemons[a]
    t0 = first(recs, "take0", t_pub - 10**6, lambda r: r.get("e") == e)
    t1 = first(recs, "take1", t_pub - 10**6, lambda r: r.get("e") == e)
    rc = first(recs, "recompose1", t0["t"]) if t0 else None
    ss = first(recs, "state_sent", rc["t"], lambda r: r.get("phi", -1) >= rc["phi"]) if rc else None
    arr = first(recs, "arrive", t_pub - 10**6, lambda r: r.get("e") == e)
    wr = first(recs, "written", t_pub - 10**6, lambda r: e in r["es"])
    f1 = first(recs, "flush1", t_pub - 10**6, lambda r: e in r["es"] and r["ok"])
    if not (t0 and t1 and rc and ss):
        cause["untraced"] += 1
        continue
    if rc["t"] > t1["t"] + 1e6:
        c = "recompose deferred to the tick"
    elif not t0["urgent"]:
        c = "taken at a tick"
    else:
        c = "urgent"
    cause[c] += 1
    rows.append(
        (
            pmax,
            smax,
            pmax - smax,
            c,
            a,
            ms(arr["t"]),
            ms(t0["t"]),
            ms(rc["t"]),
            ms(wr["t"]) if wr else -1,
            ms(f1["t"]),
            ms(ss["t"]),
        )
    )
rows.sort(reverse=True)
print("events:", len(rows), dict(cause))
print(
    "phi-store at the all-daemon max: p50 %.1f p90 %.1f"
    % tuple(np.percentile([r[2] for r in rows], [50, 90]))
)
print(
    "top 12 by phi max: phi store gap cause agent | arrive take0 recomposed written fsynced state_sent (ms from put)"
)
for r in rows[:12]:
    print("%.1f %.1f %.1f %s %s | %.1f %.1f %.1f %.1f %.1f %.1f" % r)
for c in set(r[3] for r in rows):
    v = [r[0] for r in rows if r[3] == c]
    print(c, len(v), "phi max p50 %.1f max %.1f" % (np.median(v), max(v)))
