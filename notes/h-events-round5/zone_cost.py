# ruff: noqa  (a measurement script kept with its note, not part of the package)
"""What one recompose costs while no-go zones are in force (the raster path), by events."""

import sys, time

sys.path.insert(0, "tests/swarmd")
import numpy as np
from core_inputs import settings, event
from swarmd.books import target_from_books
from swarmd.core import AgentCore
from swarmd.zones import target_phik

core = AgentCore(settings())
zones = (np.array([[0.2, 0.2], [0.4, 0.2], [0.4, 0.4], [0.2, 0.4]]),)
from protocol.models import Event

for n in (30, 300, 1000):
    events = [
        Event(
            id=f"e{i}",
            kind="ee" if i % 2 else "dd",
            status="active",
            position=(0.1 + 0.8 * (i % 97) / 97, 0.1 + 0.8 * (i % 89) / 89),
            origin="op",
            time=1.0,
            revision=0,
        )
        for i in range(n)
    ]
    ts = []
    for _ in range(20):
        t = time.perf_counter()
        target = target_from_books(core.settings.role, events, [])
        target_phik(target, core.basis, zones)
        ts.append((time.perf_counter() - t) * 1e3)
    print(f"{n} events, 1 zone: recompose p50 {np.median(ts):.2f} ms max {max(ts):.2f}")
print("load", open("/proc/loadavg").read().strip())
