"""One obstacle run of `swarmctl bench ground` (its `ground_run`), its counts as JSON:
`python notes/h-stand/one.py SEED zones|nozones [DURATION]`."""

from __future__ import annotations

import json
import sys
from dataclasses import asdict

from tools.bench.coverage import machine_load
from tools.bench.ground import ground_run

seed, zones = int(sys.argv[1]), sys.argv[2] == "zones"
duration = float(sys.argv[3]) if len(sys.argv) > 3 else 300.0
result = ground_run((seed, zones, 12, duration, 1.5))
print(json.dumps({**asdict(result), "machine": machine_load()}), flush=True)
