#!/bin/sh
# main and branch sweeps alternating, from /tmp trees (PYTHONSAFEPATH=1 PYTHONPATH=<tree>)
PY=/work/wt-cpu/.venv/bin/python
cd /tmp
for round in 1 2; do
  for t in base cur; do
    echo "=== $t round $round start $(date -u +%T) load $(cut -d' ' -f1-3 /proc/loadavg)"
    PYTHONSAFEPATH=1 PYTHONPATH=/tmp/hcpu7/trees/$t $PY -c "import sys; from tools.cli import main; sys.argv[0]='swarmctl'; sys.exit(main())" bench bus --sweep 4,8,16 --seconds 20 --json > /tmp/hcpu7/sweep-$t-$round.json 2> /tmp/hcpu7/sweep-$t-$round.err
    echo "=== $t round $round end $(date -u +%T) rc $? load $(cut -d' ' -f1-3 /proc/loadavg)"
  done
done
