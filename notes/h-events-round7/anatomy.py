# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""The tail's anatomy from one traced run (the tracer: notes/h-events-round7/sitecustomize.py).

usage: python anatomy.py <trace dir> [top]
Per event and daemon: publish -> callback (wire) -> admission start (inbox wait, by what the
loop was doing when it arrived) -> admitted -> written -> fsync done -> bench sees the store;
admitted -> phi recomposed -> state with it handed to Zenoh -> bench sees that state."""

import glob, json, os, sys
from bisect import bisect_left
import numpy as np

d = sys.argv[1]
top = int(sys.argv[2]) if len(sys.argv) > 2 else 6
bench = [json.loads(l) for f in glob.glob(f"{d}/bench-*.jsonl") for l in open(f) if l.strip()]
B = {r["e"]: r for r in bench if r["s"] == "bench"}
order = sorted(B, key=lambda e: B[e]["t_pub"])
index = {e: i for i, e in enumerate(order)}


def pct(v):
    v = np.asarray(v)
    return f"{np.percentile(v, 50):.1f}/{np.percentile(v, 90):.1f}/{np.percentile(v, 99):.1f}/{v.max():.1f} (n {len(v)})"


rows = {}  # (e, agent) -> dict of stage ms
for f in glob.glob(f"{d}/daemon-*.jsonl"):
    agent = os.path.basename(f).split("-")[1]
    recs = [json.loads(l) for l in open(f) if l.strip()]
    recs.sort(key=lambda r: r["t"])
    ts = [r["t"] for r in recs]
    by = {}
    for r in recs:
        by.setdefault(r["s"], []).append(r)
    for e, b in B.items():
        t_pub = b["t_pub"]
        arr = next((r for r in by.get("arrive", []) if r.get("e") == e), None)
        t0 = next((r for r in by.get("take0", []) if r.get("e") == e), None)
        t1 = next((r for r in by.get("take1", []) if r.get("e") == e), None)
        w = next((r for r in by.get("written", []) if e in r.get("es", [])), None)
        f1 = next((r for r in by.get("flush1", []) if e in r.get("es", []) and r["ok"]), None)
        if not (arr and t0 and t1 and f1 and w):
            continue
        rc = next((r for r in by.get("recompose1", []) if r["t"] >= t0["t"]), None)
        row = {"agent": agent, "e": e, "via_urgent": t0.get("urgent", False)}
        row["wire"] = (arr["t"] - t_pub) / 1e6
        # What the loop was doing when the event arrived.
        state = "idle"
        i = bisect_left(ts, arr["t"])
        for r in reversed(recs[max(0, i - 400) : i]):
            s = r["s"]
            if s in ("ctl0",):
                state = "in_tick:control"
                break
            if s in ("drain0",):
                state = "in_tick:drain"
                break
            if s in ("drain1", "ctl1"):
                state = "in_tick:sync_or_other"
                break
            if s == "tick0":
                state = "in_tick:start"
                break
            if s in ("tick1", "urgent1"):
                state = "idle"
                break
            if s == "urgent0":
                state = "in_urgent"
                break
        row["arrived"] = state
        row["inbox"] = (t0["t"] - arr["t"]) / 1e6
        row["admit"] = (t1["t"] - t0["t"]) / 1e6
        row["to_write"] = (w["t"] - t1["t"]) / 1e6
        row["fsync"] = (f1["t"] - w["t"]) / 1e6
        if agent in b["written"]:
            row["store"] = b["written"][agent]
            # The bench sees the bytes in the journal: written, not necessarily synced.
            row["bench_store_lag"] = (t_pub + row["store"] * 1e6 - w["t"]) / 1e6
        if rc:
            row["recompose"] = (rc["t"] - t1["t"]) / 1e6  # <= 0: recomposed inside the take
            rev = rc.get("phi")
            ready = max(rc["t"], f1["t"])
            ss = next(
                (
                    r
                    for r in by.get("state_sent", [])
                    if r["t"] >= ready and (r.get("phi") or 0) >= (rev or 0)
                ),
                None,
            )
            if ss:
                row["ready_to_sent"] = (ss["t"] - ready) / 1e6
                row["phi_before_fsync"] = rc["t"] < f1["t"]
                ph = b["phi"].get(agent)
                if ph is not None:
                    row["phi"] = ph
                    row["sent_to_bench"] = (t_pub + ph * 1e6 - ss["t"]) / 1e6
        rows[(e, agent)] = row

stages = [
    "wire",
    "inbox",
    "admit",
    "to_write",
    "fsync",
    "bench_store_lag",
    "recompose",
    "ready_to_sent",
    "sent_to_bench",
]
print(f"{d}: {len(B)} events, {len(rows)} event x daemon rows")
print("per event x daemon, ms p50/p90/p99/max:")
for s in stages:
    v = [r[s] for r in rows.values() if r.get(s) is not None]
    if v:
        print(f"  {s:16s} {pct(v)}")
for st in sorted({r["arrived"] for r in rows.values()}):
    v = [r["inbox"] for r in rows.values() if r["arrived"] == st]
    print(f"  inbox | arrived {st:22s} {pct(v)}")
# all-daemon max per event (as the bench's figure)
for what in ("store", "phi"):
    per = []
    for e in order:
        b = B[e]
        vals = b["written" if what == "store" else "phi"]
        if len(vals) == 8:
            a = max(vals, key=vals.get)
            per.append((vals[a], e, a))
    per.sort(reverse=True)
    allv = [p[0] for p in per]
    print(
        f"\nall-daemon {what}: {pct(allv)}; the slowest {top} events (index, slowest daemon, stages ms):"
    )
    for v, e, a in per[:top]:
        r = rows.get((e, a), {})
        parts = " ".join(f"{s}={r[s]:.1f}" for s in stages if r.get(s) is not None)
        print(
            f"  {v:7.1f} #{index[e]:3d} {a} arrived={r.get('arrived')} urgent={r.get('via_urgent')} {parts}"
        )

# Counterfactuals: the all-daemon phi p99 with one stage of every row set to that stage's
# median (what that stage's tail adds to the bench's figure).
phi_rows = [r for r in rows.values() if r.get("phi") is not None]
med = {s: float(np.median([r[s] for r in phi_rows if r.get(s) is not None])) for s in stages}


def p99_with(replace):
    per = {}
    for r in phi_rows:
        v = r["phi"]
        for s in replace:
            if r.get(s) is not None:
                v += med[s] - r[s]
        per.setdefault(r["e"], []).append(v)
    m = [max(v) for v in per.values() if len(v) == 8]
    return np.percentile(m, 99), np.percentile(m, 50), len(m)


print("\nall-daemon phi p99 (p50) with one stage cut to its median in every row:")
print(
    f"  as measured            {p99_with([])[0]:.1f} ({p99_with([])[1]:.1f}), n {p99_with([])[2]}"
)
for s in ["wire", "inbox", "admit", "to_write", "fsync", "ready_to_sent", "sent_to_bench"]:
    a, b, n = p99_with([s])
    print(f"  {s:22s} {a:.1f} ({b:.1f})")
a, b, n = p99_with(["inbox", "fsync"])
print(f"  inbox + fsync          {a:.1f} ({b:.1f})")
a, b, n = p99_with(["inbox", "wire"])
print(f"  inbox + wire           {a:.1f} ({b:.1f})")
# Only the inbox wait of events that landed in a control step cut (to the idle median).
idle = float(np.median([r["inbox"] for r in phi_rows if r["arrived"] == "idle"]))
per = {}
for r in phi_rows:
    v = r["phi"] - (r["inbox"] - idle if r["arrived"].startswith("in_tick") else 0.0)
    per.setdefault(r["e"], []).append(v)
m = [max(v) for v in per.values() if len(v) == 8]
print(f"  no wait for a tick     {np.percentile(m, 99):.1f} ({np.percentile(m, 50):.1f})")
