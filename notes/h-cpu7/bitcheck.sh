#!/bin/sh
# Behaviour check, base tree vs this one: the sim's final_metric per agent and the coverage
# bench's rows (apart from run_seconds). Usage: bitcheck.sh TREE OUTDIR
# Runs from /tmp with PYTHONSAFEPATH=1 PYTHONPATH=TREE so TREE's code is what runs.
tree=$1; out=$2; py=/work/wt-cpu/.venv/bin/python
mkdir -p "$out"; cd /tmp || exit 1
run() { PYTHONSAFEPATH=1 PYTHONPATH="$tree" nice -n 19 "$py" -c 'import sys; from tools.cli import main; sys.argv[0] = "swarmctl"; main()' "$@"; }
run sim ee-dd --seed 1 --duration 20 --no-figures --out "$out/sim1" > "$out/sim1.txt" 2>&1
grep -r final_metric "$out/sim1/summary.json" > "$out/sim1.final"
run bench coverage --seeds 0,1 --duration 20 --processes 1 --json > "$out/cov.json" 2> "$out/cov.err"
"$py" -c '
import json, sys
d = json.load(open(sys.argv[1]))
def strip(o):
    if isinstance(o, dict):
        return {k: strip(v) for k, v in o.items() if k not in ("run_seconds", "elapsed_s") and not k.startswith("load")}
    if isinstance(o, list):
        return [strip(v) for v in o]
    return o
json.dump(strip(d), open(sys.argv[2], "w"), indent=1, sort_keys=True)
' "$out/cov.json" "$out/cov.stripped.json"
