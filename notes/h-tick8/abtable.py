import re
import sys
from pathlib import Path

runs = []
cur = None
for line in Path(sys.argv[1]).read_text().splitlines():
    if line.startswith("== "):
        cur = {"tree": "base" if "base" in line else "br"}
        runs.append(cur)
        continue
    m = re.match(r"ticks \d+ last_metric (\S+) total (\d+)", line)
    if m:
        cur["total"] = float(m.group(2))
        cur["metric"] = m.group(1)
        continue
    m = re.match(r"\s*([\d.]+) us/tick\s+([\d.]+) calls/tick\s+(\S+)", line)
    if m:
        cur[m.group(3)] = float(m.group(1))
        cur["calls:" + m.group(3)] = float(m.group(2))
best = {"base": {}, "br": {}}
for r in runs:
    for k, v in r.items():
        if k in ("tree", "metric") or k.startswith("calls:"):
            continue
        b = best[r["tree"]]
        b[k] = min(b.get(k, 1e9), v)
print("metrics", sorted({r["tree"] + " " + r["metric"] for r in runs}))
print("totals per run", [(r["tree"], r["total"]) for r in runs])
print("| function | calls/tick | base | branch | change |\n| --- | --- | --- | --- | --- |")
for k in sorted(best["base"], key=lambda k: -best["base"][k]):
    c = runs[0].get("calls:" + k, "")
    base, branch = best["base"][k], best["br"].get(k, float("nan"))
    print(f"| `{k}` | {c} | {base:.1f} | {branch:.1f} | {branch - base:+.1f} |")
