"""Record a 16-daemon bus-bench load window into ROOT (kept), for the replay bench.

Usage: python notes/h-tick/record16.py ROOT [DAEMONS] [SECONDS]
"""

import json
import sys
from pathlib import Path

from tools.bench.bus_phases import run_load

root = Path(sys.argv[1])
root.mkdir(parents=True, exist_ok=True)
daemons = int(sys.argv[2]) if len(sys.argv) > 2 else 16
seconds = float(sys.argv[3]) if len(sys.argv) > 3 else 20.0
out = run_load(root, daemons, seconds, watch=False)
print(json.dumps(out, default=str)[:3000])
