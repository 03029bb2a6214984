#!/bin/bash
# usage: bench.sh <code dir> outfile [tracedir|-] [extra bench args...]
dir=$1; out=$2; trace=$3; shift 3
cd /tmp
extra=""
if [ -n "$trace" ] && [ "$trace" != "-" ]; then rm -rf $trace; mkdir -p $trace; export EVTRACE_DIR=$trace; extra=":/tmp/ev7-trace"; fi
echo "start $(date -u +%T) $(cat /proc/loadavg)" > $out
PYTHONSAFEPATH=1 PYTHONPATH=$dir$extra ${NICE:-nice -n -10} /work/wt-events/.venv/bin/python -c "import sys; from tools.cli import main; sys.argv[0]='swarmctl'; main(sys.argv[1:])" bench bus --daemons 8 --events ${EVENTS:-100} --seconds 0 --fast-rate-hz 0 --blackhole-events ${BH:-0} --json "$@" >> $out 2>&1
echo "end $(date -u +%T) $(cat /proc/loadavg)" >> $out
