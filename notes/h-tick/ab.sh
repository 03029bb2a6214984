#!/bin/sh
# Usage: ab.sh BASE_TREE BRANCH_TREE DAEMONS SECONDS TAG -- two fleets side by side, from /tmp.
A=$1; B=$2; N=$3; S=$4; TAG=$5
PY=/work/wt-tick/.venv/bin/python
SCRIPT=/work/wt-tick/notes/h-tick/record16.py
cd /tmp
PYTHONSAFEPATH=1 PYTHONPATH=$A nice -n 5 $PY $SCRIPT /tmp/tick-ab-$TAG-A $N $S A-$TAG > /tmp/tick-ab-$TAG-A.out 2>/tmp/tick-ab-$TAG-A.err &
PYTHONSAFEPATH=1 PYTHONPATH=$B nice -n 5 $PY $SCRIPT /tmp/tick-ab-$TAG-B $N $S B-$TAG > /tmp/tick-ab-$TAG-B.out 2>/tmp/tick-ab-$TAG-B.err &
wait
cat /tmp/tick-ab-$TAG-A.out /tmp/tick-ab-$TAG-B.out
