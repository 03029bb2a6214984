# ruff: noqa
# Measurement script of notes/h-rss-round8.md (venv python; smaps.py from notes/h-mem-round7 copied to /tmp/hrss/scripts).
import json, sys, collections, glob

rows = collections.defaultdict(list)
for f in sys.argv[1:]:
    for l in open(f):
        r = json.loads(l)
        rows[r["t"]].append(r)
for t in sorted(rows):
    rs = rows[t]
    print(
        f"t={t:5.0f} n={len(rs)} "
        + " ".join(
            f"{k}={sum(r[k] for r in rs) / len(rs):.2f}"
            for k in ("rss", "arena", "used", "free", "top", "mmapped")
        )
    )
