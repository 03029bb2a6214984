"""One bus-bench load window into ROOT (kept: the daemons' recordings feed replaybench.py);
prints a one-line summary (CPU, CPU ms per tick worked, overruns, RSS, load).

Usage: python notes/h-tick/record16.py ROOT [DAEMONS] [SECONDS] [TAG]
"""

import json
import sys
from pathlib import Path

from tools.bench.bus_phases import run_load

root = Path(sys.argv[1])
root.mkdir(parents=True, exist_ok=True)
daemons = int(sys.argv[2]) if len(sys.argv) > 2 else 16
seconds = float(sys.argv[3]) if len(sys.argv) > 3 else 20.0
tag = sys.argv[4] if len(sys.argv) > 4 else ""
out = run_load(root, daemons, seconds, watch=False, ready_timeout=240.0)
totals = out["per_agent_summary"]
line = {
    "tag": tag,
    "daemons": daemons,
    "seconds": out["seconds"],
    "cpu_pct": totals["cpu_pct"]["mean"],
    "cpu_ms_per_tick": totals["cpu_ms_per_tick"]["mean"],
    "overrun_pct": totals["overrun_pct"]["mean"],
    "rss_mb": totals["rss_mb"]["mean"],
    "load_start": out["host"].get("loadavg_1m_start"),
    "load_end": out["host"].get("loadavg_1m_end"),
}
(root / "summary.json").write_text(json.dumps(out, default=str))
print(json.dumps(line))
