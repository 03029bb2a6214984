# ruff: noqa  (a measurement script kept with its note, not part of the package)
import glob
import json
import sys

import numpy as np


def load(f):
    t = open(f).read()
    i = t.index("{\n")
    j = t.rindex("}")
    return t.splitlines()[0], json.loads(t[i : j + 1])


for pat in sys.argv[1:]:
    pooled = {"store_write": [], "phi_state": []}
    print(f"== {pat}")
    for f in sorted(glob.glob(pat)):
        try:
            start, r = load(f)
        except Exception as e:
            print(f, "unreadable", e)
            continue
        ev = r["event_propagation"][0]
        s = ev["all_daemons_samples_ms"]
        host = ev["host"]
        line = []
        for k in ("store_write", "phi_state"):
            v = np.asarray(s[k])
            pooled[k] += list(v)
            line.append(
                f"{k.split('_')[0]} p50/p90/p99 {np.percentile(v, 50):.1f}/{np.percentile(v, 90):.1f}/{np.percentile(v, 99):.1f}"
            )
        print(
            f"  {f.split('/')[-1]}: load {host['loadavg_1m_start']}-{host['loadavg_1m_end']} others {host['other_cpu_pct']}% | "
            + " | ".join(line)
            + f" | overruns {ev['overrun_pct']}% missing {ev['missing']}"
            + f" | tick p50 {ev['tick_work_ms_p50']} ms fleet {host['fleet_cpu_pct']}% bench {host['bench_cpu_pct']}%"
        )
        bh = r.get("blackhole")
        if bh:
            m = bh["live_daemons_ms"]
            print(
                f"     blackhole ({bh['events']} events, {bh['black_hole']} frozen): store p50/p99 {m['store_write']['p50']}/{m['store_write']['p99']}"
                f" phi p50/p99 {m['phi_state']['p50']}/{m['phi_state']['p99']} missing {bh['missing']} caught up {bh['caught_up_after_thaw_s']} s"
            )
    for k, v in pooled.items():
        if v:
            v = np.asarray(v)
            print(
                f"  pooled {k}: n={len(v)} p50 {np.percentile(v, 50):.1f} p90 {np.percentile(v, 90):.1f} p99 {np.percentile(v, 99):.1f}"
            )
