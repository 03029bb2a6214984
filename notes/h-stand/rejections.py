"""Run one ground seed for DURATION s and print every tick the core turned into a stop
because it raised (its `Rejected("internal:...")`): `python notes/h-stand/rejections.py SEED
zones|nozones DURATION`."""

from __future__ import annotations

import sys
import traceback

import swarmd.core as core_module
from tools.bench import ground as g

seed, zones, duration = int(sys.argv[1]), sys.argv[2] == "zones", float(sys.argv[3])
original_tick = core_module.AgentCore._tick
seen: dict[str, int] = {}


def tick(self, item):  # type: ignore[no-untyped-def]
    try:
        return original_tick(self, item)
    except Exception:
        key = self.settings.agent
        seen[key] = seen.get(key, 0) + 1
        if seen[key] <= 3:
            print(f"{item.now:.1f} {key}", traceback.format_exc(limit=-4), flush=True)
        raise


core_module.AgentCore._tick = tick  # type: ignore[method-assign]
swarm, scenario, _ = g._ground_swarm(seed, zones, 12, duration, 1.5)
swarm.run()
print("raised per agent:", seen, flush=True)
