#!/bin/bash
# usage: bench2.sh <code dir> outfile [tracedir]
dir=$1; out=$2; trace=$3
cd /tmp
args="['bench','bus','--daemons','8','--events','100','--seconds','0','--fast-rate-hz','0','--blackhole-events','0','--json']"
extra=""
if [ -n "$trace" ]; then mkdir -p $trace; export EVTRACE_DIR=$trace; extra=":/tmp/ev-trace"; fi
echo "start $(date -u +%T) $(cat /proc/loadavg)" > $out
PYTHONSAFEPATH=1 PYTHONPATH=$dir$extra /work/wt-events/.venv/bin/python -c "import sys; from tools.cli import main; sys.argv[0]='swarmctl'; main($args)" >> $out 2>&1
echo "end $(date -u +%T) $(cat /proc/loadavg)" >> $out
