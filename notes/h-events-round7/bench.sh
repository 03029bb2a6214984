#!/bin/bash
# usage: bench.sh <code dir> outfile  (EV7_RT=prio to give the daemons' loop threads SCHED_RR)
dir=$1; out=$2; shift 2
cd /tmp
echo "start $(date -u +%T) $(cat /proc/loadavg) rt=${EV7_RT:-none}" > $out
PYTHONSAFEPATH=1 PYTHONPATH=$dir${XP:-} nice -n -10 /work/wt-events/.venv/bin/python -c "import sys; from tools.cli import main; sys.argv[0]='swarmctl'; main(sys.argv[1:])" bench bus --daemons 8 --events ${EVENTS:-100} --seconds 0 --fast-rate-hz 0 --blackhole-events 0 --json "$@" >> $out 2>&1
echo "end $(date -u +%T) $(cat /proc/loadavg)" >> $out
