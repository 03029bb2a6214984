# ruff: noqa  (a throw-away diagnostic of round 7)
# pool the bench's JSON lines (files given), dropping starved runs: the geometric mean with the bench's bootstrap CI
import json, sys

sys.path.insert(0, "/work/wt-mav")
from tools.bench.ground_mavlink import geometric_mean_ci

rows = [json.loads(l) for f in sys.argv[1:] for l in open(f) if l.startswith('{"')]
kept = [r for r in rows if not r.get("starved")]
print(
    "runs",
    len(rows),
    "starved (dropped):",
    [(r["seed"], min(r["daemon_ticks"].values())) for r in rows if r.get("starved")],
)
print(
    "kept:", [(r["seed"], r["E_over_oracle_ticks"], min(r["daemon_ticks"].values())) for r in kept]
)
for k in ("ticks", "late"):
    m, lo, hi = geometric_mean_ci([r[f"E_over_oracle_{k}"] for r in kept])
    print(f"{k}: {m:.2f} [{lo:.2f}, {hi:.2f}] n={len(kept)}")
print(
    "close pairs %.3f, oracle's %.3f"
    % (
        sum(r["close_pairs"] for r in kept) / len(kept),
        sum(r["oracle_close_pairs"] for r in kept) / len(kept),
    )
)
