#!/bin/bash
# absweep.sh TAG ROUNDS: base and cur alternating, --sweep 2,16 --seconds 20
for i in $(seq 1 $2); do for t in base cur; do
cd /tmp && PYTHONSAFEPATH=1 PYTHONPATH=/tmp/s26/$t nice -n -10 /work/main/.venv/bin/python -c "from tools.cli import main; main()" bench bus --sweep 2,16 --seconds 20 --json > /tmp/s26/$1-$t-$i.json 2>/dev/null
/work/main/.venv/bin/python -c "
import json;d=json.load(open('/tmp/s26/$1-$t-$i.json'));r=d["rows"][-1]
print('$t',$i,{k:r.get(k) for k in ('cpu_pct','rss_mb','uss_mb','overrun_pct','received_hz')}, r['host'])"
done; done
