"""Capture a1's inputs of an in-process ee-dd swarm of N agents (each tick preceded by every
peer's latest state, as a daemon hears them), pickled for `replaybench.py`.

    python notes/h-rx/capture.py OUT.pkl [AGENTS] [DURATION]
"""

from __future__ import annotations

import pickle
import sys

from tools.bench.recorder import capture

out = sys.argv[1]
agents = int(sys.argv[2]) if len(sys.argv) > 2 else 16
duration = float(sys.argv[3]) if len(sys.argv) > 3 else 20.0
_, fed, _ = capture(agents, duration)
with open(out, "wb") as f:
    pickle.dump({"agents": agents, "duration": duration, "inputs": [i for i, _ in fed]}, f)
kinds: dict[str, int] = {}
for item, _ in fed:
    name = type(item).__name__
    if name == "Received":
        name += ":" + item.key.split("/")[2]
    kinds[name] = kinds.get(name, 0) + 1
print(len(fed), "inputs", kinds)
