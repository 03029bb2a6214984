# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""The control step (core.feed(Tick)) per daemon: wall, the loop thread's CPU, and its wait
on the run queue (/proc/thread-self/schedstat); what is left is waiting off the run queue
(the GIL held by another thread of the daemon). usage: python ctl_wall.py <trace dir>"""

import glob, json, sys
import numpy as np

W, C, Q = [], [], []
for f in sorted(glob.glob(f"{sys.argv[1]}/daemon-*.jsonl")):
    last = None
    for l in open(f):
        r = json.loads(l)
        if r["s"] == "ctl0":
            last = r
        elif r["s"] == "ctl1" and last:
            W.append((r["t"] - last["t"]) / 1e6)
            C.append((r["c"] - last["c"]) / 1e6)
            if "q" in r and "q" in last:
                Q.append((int(r["q"][1]) - int(last["q"][1])) / 1e6)
            last = None
W, C, Q = map(np.asarray, (W, C, Q))
print(f"control steps: {len(W)}")
for q in (50, 90, 99):
    line = f"  p{q}: wall {np.percentile(W, q):.1f} cpu {np.percentile(C, q):.1f}"
    if len(Q):
        line += f" run-queue wait {np.percentile(Q, q):.1f} off-queue (GIL, I/O) {np.percentile(W - C - Q, q):.1f}"
    print(line + " ms")
if len(Q):
    print(
        f"  sums: wall {W.sum():.0f} cpu {C.sum():.0f} run-queue {Q.sum():.0f} off-queue {(W - C - Q).sum():.0f} ms"
    )
