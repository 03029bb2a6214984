#!/bin/sh
# ab.sh TREE_A TREE_B N SECONDS TAG: two fleets side by side, per-thread CPU each
A=$1; B=$2; N=$3; S=$4; TAG=$5
PY=/work/wt-cpu/.venv/bin/python
SCRIPT=$(dirname "$0")/threads.py
cd /tmp
echo "start $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg)"
rm -rf /tmp/hcpu7/ab-$TAG-A /tmp/hcpu7/ab-$TAG-B
PYTHONSAFEPATH=1 PYTHONPATH=$A $PY $SCRIPT /tmp/hcpu7/ab-$TAG-A $N $S > /tmp/hcpu7/ab-$TAG-A.out 2>&1 &
PYTHONSAFEPATH=1 PYTHONPATH=$B $PY $SCRIPT /tmp/hcpu7/ab-$TAG-B $N $S > /tmp/hcpu7/ab-$TAG-B.out 2>&1 &
wait
echo "== A $A"; tail -10 /tmp/hcpu7/ab-$TAG-A.out
echo "== B $B"; tail -10 /tmp/hcpu7/ab-$TAG-B.out
