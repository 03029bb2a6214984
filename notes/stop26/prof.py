# ruff: noqa  (a measurement script kept with its note, not part of the package)
import sys, time, cProfile, pstats
from pathlib import Path
from swarmd.recorder import group_runs
from swarmd.inputs import Tick

segments = group_runs([Path(sys.argv[1])])[0]
inputs = [e.decode_input()[1] for s in segments for e in s.entries() if e.is_input]
core = segments[0].build_core()
ticks = [i for i in inputs if isinstance(i, Tick)]
print(len(inputs), len(ticks))
# time per tick over the run, in deciles
tt = []
pr = cProfile.Profile()
for item in inputs:
    if isinstance(item, Tick):
        s = time.thread_time_ns()
        pr.enable()
        core.feed(item)
        pr.disable()
        tt.append((time.thread_time_ns() - s) / 1e6)
    else:
        core.feed(item)
n = len(tt)
for q in range(10):
    seg = sorted(tt[q * n // 10 : (q + 1) * n // 10])
    print(q, round(seg[len(seg) // 2], 2), round(seg[-1], 2))
pstats.Stats(pr).sort_stats("cumulative").print_stats(40)
