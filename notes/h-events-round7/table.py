# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""Markdown rows from bench outputs (bench.sh / ab.sh), and each side's pooled all-daemon
figures. usage: python table.py 'glob-A' 'glob-B' [label A] [label B]"""

import glob, json, sys
import numpy as np


def load(p):
    t = open(p).read()
    try:
        j = json.loads(t[t.index("{") : t.rindex("}") + 1])
    except ValueError:
        return None
    return t.splitlines()[0].split()[1], j["event_propagation"][0]


labels = sys.argv[3:5] if len(sys.argv) > 4 else ["A", "B"]
print(
    "| run | start | load start-end | others | store p50/p90/p99 | phi p50/p90/p99 | tick p50 | overruns |"
)
print("|---|---|---|---|---|---|---|---|")
pooled = {}
for side, pattern, label in zip("AB", sys.argv[1:3], labels):
    for p in sorted(glob.glob(pattern)):
        r = load(p)
        name = p.split("/")[-1].removesuffix(".out")
        if r is None:
            print(f"| {name} ({label}) | - | failed | | | | | |")
            continue
        start, ev = r
        h = ev["host"]
        s = ev["all_daemons_samples_ms"]
        cells = []
        for k in ("store_write", "phi_state"):
            v = np.asarray(s[k])
            pooled.setdefault((label, k), []).extend(s[k])
            cells.append("/".join(f"{np.percentile(v, q):.1f}" for q in (50, 90, 99)))
        print(
            f"| {name} ({label}) | {start} | {h['loadavg_1m_start']:.1f}-{h['loadavg_1m_end']:.1f} | "
            f"{h['other_cpu_pct']:.0f} % | {cells[0]} | {cells[1]} | {ev['tick_work_ms_p50']:.1f} | {ev['overrun_pct']:.1f} % |"
        )
print()
for (label, k), v in pooled.items():
    v = np.asarray(v)
    print(
        f"pooled {label} {k}: n {len(v)} p50/p90/p99 "
        + "/".join(f"{np.percentile(v, q):.1f}" for q in (50, 90, 99))
    )
