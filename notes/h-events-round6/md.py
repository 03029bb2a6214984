# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""The bench's --json outputs as markdown rows (all-daemon max per event, ms)."""

import glob, json, sys
import numpy as np


def load(f):
    t = open(f).read()
    return t.splitlines()[0], json.loads(t[t.index("{\n") : t.rindex("}") + 1])


print(
    "| run | load start-end | others | store p50/p90/p99 | phi p50/p90/p99 | overruns | tick p50 | black hole store p50/p99 | black hole phi p50/p99 | caught up after thaw |"
)
print("|---|---|---|---|---|---|---|---|---|---|")
pooled = {}
for pat in sys.argv[1:]:
    for f in sorted(glob.glob(pat)):
        name = f.split("/")[-1][:-4]
        try:
            _, r = load(f)
        except Exception:
            print(f"| {name} | failed: {open(f).read().splitlines()[-2][:90]} |")
            continue
        ev = r["event_propagation"][0]
        h = ev["host"]
        s = ev["all_daemons_samples_ms"]
        side = (
            {"1": "main", "2": "branch", "3": "branch without direct"}[name.split("-")[1]]
            if name.startswith("abc")
            else ("main" if "-A-" in name else "branch")
        )
        q = lambda v: "/".join(f"{np.percentile(v, p):.1f}" for p in (50, 90, 99))
        for k in ("store_write", "phi_state"):
            pooled.setdefault((side, k), []).extend(s[k])
        bh = r.get("blackhole") or {}
        m = bh.get("live_daemons_ms", {})
        b = lambda k: f"{m[k]['p50']:.1f}/{m[k]['p99']:.1f}" if k in m else "-"
        print(
            f"| {name} ({side}) | {h['loadavg_1m_start']}-{h['loadavg_1m_end']} | {h['other_cpu_pct']:.0f} % | {q(s['store_write'])} | {q(s['phi_state'])} | {ev['overrun_pct']:.1f} % | {ev['tick_work_ms_p50']:.1f} | {b('store_write')} | {b('phi_state')} | {bh.get('caught_up_after_thaw_s')} s |"
        )
for (side, k), v in sorted(pooled.items()):
    print(
        f"\npooled {side} {k}: n {len(v)} p50/p90/p99 "
        + "/".join(f"{np.percentile(v, p):.1f}" for p in (50, 90, 99))
    )
