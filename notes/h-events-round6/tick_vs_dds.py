# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""In-process: the core's tick (core.feed(Tick)) cost against the number of active DD events.
Run from the worktree root: python notes/h-events-round6/tick_vs_dds.py"""

import cProfile, io, pstats, random, sys, time

sys.path.insert(0, "tests/swarmd")
from core_inputs import event, put_event, settings, tick
from swarmd.core import AgentCore

rng = random.Random(1)
core = AgentCore(settings())
now = 0.0
core.feed(tick(now))
n = 0
prof = cProfile.Profile()
for target in (0, 10, 25, 50, 100):
    while n < target:
        now += 0.01
        e = event(f"dd{n}", kind="dd", position=(rng.uniform(0.1, 0.9), rng.uniform(0.1, 0.9)))
        core.feed(put_event(e, now))
        n += 1
    ts = []
    for i in range(40):
        now += 0.1
        t = time.perf_counter()
        if target == 50 and i == 20:
            prof.enable()
        core.feed(tick(now, (4.0 + (i % 10), 8.0)))
        if target == 50 and i == 20:
            prof.disable()
        ts.append((time.perf_counter() - t) * 1e3)
    ts.sort()
    print(f"{target:4d} DDs: tick ms p50 {ts[20]:.2f} p90 {ts[36]:.2f} max {ts[-1]:.2f}")
s = io.StringIO()
pstats.Stats(prof, stream=s).sort_stats("cumulative").print_stats(14)
print(s.getvalue()[:3000])
print("load", open("/proc/loadavg").read().strip())
