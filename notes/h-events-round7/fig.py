# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""One line per bench output: load, others, all-daemon store and phi p50/p99. usage: python fig.py OUT..."""

import json, sys

for p in sys.argv[1:]:
    t = open(p).read()
    lines = t.splitlines()
    try:
        j = json.loads(t[t.index("{") : t.rindex("}") + 1])
    except Exception as e:
        print(p, "failed", lines[-2:])
        continue
    ev = j["event_propagation"][0]
    a = ev["all_daemons_ms"]
    h = ev["host"]
    print(
        f"{p.split('/')[-1]:12s} {lines[0].split()[1]} load {h['loadavg_1m_start']:.1f}-{h['loadavg_1m_end']:.1f} others {h['other_cpu_pct']:.0f}% "
        f"store p50/p99 {a['store_write']['p50']:.1f}/{a['store_write']['p99']:.1f} phi p50/p99 {a['phi_state']['p50']:.1f}/{a['phi_state']['p99']:.1f} "
        f"tick p50 {ev['tick_work_ms_p50']:.1f} overruns {ev['overrun_pct']}%"
    )
