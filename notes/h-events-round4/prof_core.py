# ruff: noqa  (a measurement script kept with its note, not part of the package)
import sys, time

sys.path.insert(0, "tests/swarmd")
from core_inputs import settings, tick, event, put_event
from swarmd.core import AgentCore
import cProfile, pstats

core = AgentCore(settings())
core.feed(tick(0.0))
ts = []
items = [
    put_event(event(f"e{n}", position=(0.1 + n * 0.004, 0.5)), 0.05 + n * 0.1) for n in range(200)
]
pr = cProfile.Profile()
for n, it in enumerate(items):
    core.feed(tick(n * 0.1))
    t = time.perf_counter()
    if n == 100:
        pr.enable()
    core.feed(it)
    if n == 100:
        pr.disable()
    ts.append((time.perf_counter() - t) * 1e3)
ts.sort()
print("core.feed(event) ms p50 %.3f p90 %.3f max %.3f" % (ts[100], ts[180], ts[-1]))
pstats.Stats(pr).sort_stats("cumulative").print_stats(18)
