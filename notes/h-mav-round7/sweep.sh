#!/bin/bash
# usage: sweep.sh NAME SEEDS [bench args ...]
name=$1; seeds=$2; shift 2
cd /work/wt-mav && nice -n 10 .venv/bin/python -m tools.bench.ground_mavlink --vehicle replica --seeds $seeds --out /tmp/hmav7/$name "$@" > /tmp/hmav7/$name.txt 2>&1
python3 - /tmp/hmav7/$name.txt <<'PY'
import sys,json
for l in open(sys.argv[1]):
    if l.startswith('{'):
        r=json.loads(l); print(r['seed'], r['repeat'], r['E_over_oracle_ticks'], r['E_over_oracle_late'], r['oracle_end_dip'], r['close_pairs'])
    elif 'geometric' in l and 'dense' not in l: print(l.strip())
PY
