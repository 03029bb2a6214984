#!/bin/bash
# ab.sh TAG N : alternate base and disc event benches
for i in $(seq 1 $2); do for t in base disc; do
cd /tmp && PYTHONSAFEPATH=1 PYTHONPATH=/tmp/s26/$t nice -n -10 /work/main/.venv/bin/python -c "from tools.cli import main; main()" bench bus --daemons 8 --events 100 --seconds 0 --fast-rate-hz 0 --blackhole-events 0 --json > /tmp/s26/$1-$t-$i.json 2>/dev/null
/work/main/.venv/bin/python -c "
import json;d=json.load(open('/tmp/s26/$1-$t-$i.json'));e=d['event_propagation'][0];a=e['all_daemons_ms'];h=e['host']
print('$t',$i,'store p99',a['store_write']['p99'],'phi p99',a['phi_state']['p99'],'p50',a['phi_state']['p50'],'tick',e['tick_work_ms_p50'],'ovr',e['overrun_pct'],'load',h['loadavg_1m_start'],h['loadavg_1m_end'],'fleet',h['fleet_cpu_pct'],'other',h['other_cpu_pct'])"
done; done
