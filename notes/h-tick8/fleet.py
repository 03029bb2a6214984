import json
from pathlib import Path

from tools.bench.bus_phases import run_load

out = run_load(Path("/tmp/htick/fleet16"), 16, 20, watch=False)
print(json.dumps(out, default=str)[:3000])
