# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""The thawed daemon's timeline: links, fetches, fetched events taken and synced, ms after thaw."""

import json, sys

recs = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
ticks = [r["t"] for r in recs if r["s"] == "tick0"]
gap = max(range(1, len(ticks)), key=lambda i: ticks[i] - ticks[i - 1])
thaw = ticks[gap]
print("frozen for %.2f s" % ((ticks[gap] - ticks[gap - 1]) / 1e9))
n = 0
for r in recs:
    if r["t"] < thaw - 2e8:
        continue
    s = r["s"]
    d = {k: v for k, v in r.items() if k not in ("t", "s")}
    if s == "take0" and r.get("e", "").startswith("blackhole"):
        n += 1
        if n not in (1, 20):
            continue
        d["n"] = n
    elif s == "flush1" and any(e.startswith("blackhole") for e in r.get("es", [])):
        d = {"events": len(r["es"])}
    elif s not in ("link", "fetch"):
        continue
    print("%+8.1f ms %s %s" % ((r["t"] - thaw) / 1e6, s, d))
    if r["t"] - thaw > 3e9:
        break
