# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""Per-stage timeline of each event at each daemon, from the tracer's files."""

import glob
import json
import sys

import numpy as np

d = sys.argv[1]
bench = [json.loads(l) for f in glob.glob(f"{d}/bench-*.jsonl") for l in open(f) if l.strip()]
B = {r["e"]: r for r in bench if r["s"] == "bench"}
puts = {}
for r in bench:
    if r["s"] in ("put0", "put1"):
        puts[(r["e"], r["s"])] = r["t"]
daemons = {}
for f in glob.glob(f"{d}/daemon-*.jsonl"):
    agent = f.split("daemon-")[1].split("-")[0]
    daemons[agent] = [json.loads(l) for l in open(f) if l.strip()]

cum = {
    k: []
    for k in (
        "put_return",
        "arrive",
        "take0",
        "take1",
        "flush0",
        "flush1",
        "store_seen",
        "recompose1",
        "state_queued",
        "state_sent",
        "phi_seen",
    )
}
delta = {
    k: []
    for k in (
        "put",
        "wire",
        "inbox_wait",
        "admit+persist_q+recompose",
        "to_flush_start",
        "flush(fsync)",
        "recompose_after_take",
        "queue_state",
        "outbox_thread",
        "state_wire+observer",
        "store_poll_after_flush1",
    )
}
urgent = {"urgent": 0, "tick": 0}
deferred = 0
bypath = {}
for e, b in B.items():
    t_pub = b["t_pub"]
    ms = lambda t: (t - t_pub) / 1e6
    for a, recs in daemons.items():
        if a not in b["written"] or a not in b["phi"]:
            continue

        def first(stage, after=0, pred=lambda r: True):
            for r in recs:
                if r["s"] == stage and r["t"] >= after and pred(r):
                    return r
            return None

        arr = first("arrive", t_pub - 10**6, lambda r: r.get("e") == e)
        t0 = first("take0", t_pub - 10**6, lambda r: r.get("e") == e)
        t1 = first("take1", t_pub - 10**6, lambda r: r.get("e") == e)
        f0 = first("flush0", t_pub - 10**6, lambda r: e in r["es"])
        f1 = first("flush1", t_pub - 10**6, lambda r: e in r["es"] and r["ok"])
        if not (arr and t0 and t1 and f0 and f1):
            continue
        rc = first("recompose1", t0["t"], lambda r: True)
        if rc is None:
            continue
        rev = rc["phi"]
        sq = first("state_queued", rc["t"], lambda r: r.get("phi", -1) >= rev)
        ss = first("state_sent", rc["t"], lambda r: r.get("phi", -1) >= rev)
        if not (sq and ss):
            continue
        urgent["urgent" if t0["urgent"] else "tick"] += 1
        bypath.setdefault(("urgent" if t0["urgent"] else "tick"), []).append(
            (
                ms(t_pub + b["written"][a] * 1e6),
                ms(t_pub + b["phi"][a] * 1e6),
                (ss["t"] - rc["t"]) / 1e6,
            )
        )
        if rc["t"] > t1["t"]:
            deferred += 1
        store_seen = t_pub + b["written"][a] * 1e6
        phi_seen = t_pub + b["phi"][a] * 1e6
        vals = dict(
            put_return=puts.get((e, "put1"), t_pub),
            arrive=arr["t"],
            take0=t0["t"],
            take1=t1["t"],
            flush0=f0["t"],
            flush1=f1["t"],
            store_seen=store_seen,
            recompose1=rc["t"],
            state_queued=sq["t"],
            state_sent=ss["t"],
            phi_seen=phi_seen,
        )
        for k, v in vals.items():
            cum[k].append(ms(v))
        delta["put"].append(ms(vals["put_return"]))
        delta["wire"].append((arr["t"] - t_pub) / 1e6)
        delta["inbox_wait"].append((t0["t"] - arr["t"]) / 1e6)
        delta["admit+persist_q+recompose"].append((t1["t"] - t0["t"]) / 1e6)
        delta["to_flush_start"].append((f0["t"] - t1["t"]) / 1e6)
        delta["flush(fsync)"].append((f1["t"] - f0["t"]) / 1e6)
        delta["recompose_after_take"].append((rc["t"] - t1["t"]) / 1e6)
        delta["queue_state"].append((sq["t"] - rc["t"]) / 1e6)
        delta["outbox_thread"].append((ss["t"] - sq["t"]) / 1e6)
        delta["state_wire+observer"].append((phi_seen - ss["t"]) / 1e6)
        delta["store_poll_after_flush1"].append((store_seen - f1["t"]) / 1e6)


def row(name, v):
    v = np.asarray(v)
    return f"| {name} | {len(v)} | {np.percentile(v, 50):.1f} | {np.percentile(v, 90):.1f} | {np.percentile(v, 99):.1f} | {v.max():.1f} |"


print(
    f"taken urgently {urgent['urgent']}, at a tick {urgent['tick']}; phi recomposed after the take returned (at a later tick or take): {deferred}"
)
print(
    "\nms from the operator's put (t_pub), per event and daemon\n\n| stage reached | n | p50 | p90 | p99 | max |\n|---|---|---|---|---|---|"
)
for k, v in cum.items():
    print(row(k, v))
print("\nms per stage (deltas)\n\n| stage | n | p50 | p90 | p99 | max |\n|---|---|---|---|---|---|")
for k, v in delta.items():
    print(row(k, v))

print(
    "\nby path (where the daemon took the event): ms from the put, p50/p90/p99\n\n| taken | n | store | phi | recompose -> state handed to Zenoh |\n|---|---|---|---|---|"
)
for k, v in bypath.items():
    v = np.asarray(v)
    f = lambda c: "/".join(f"{np.percentile(v[:, c], q):.1f}" for q in (50, 90, 99))
    print(f"| {k} | {len(v)} | {f(0)} | {f(1)} | {f(2)} |")

if len(sys.argv) > 2:
    # per event: the worst daemon and why
    print("\nper event worst daemon (store, phi) and the stage that dominated")
    import collections

    worst = collections.Counter()
    for e, b in B.items():
        if len(b["phi"]) < len(daemons):
            continue
        a = max(b["phi"], key=b["phi"].get)
        worst[a] += 1
    print(worst)
