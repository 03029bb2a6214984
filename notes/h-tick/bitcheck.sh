#!/bin/sh
# Usage: bitcheck.sh TREE OUT  -- the runs whose results must not change, from TREE.
TREE=$1; OUT=$2; mkdir -p $OUT
cd /tmp && export PYTHONSAFEPATH=1 PYTHONPATH=$TREE
PY=/work/wt-tick/.venv/bin/python
$PY -c "from tools.cli import main; main()" sim ee-dd --seed 1 --duration 20 --out $OUT/dd1 > $OUT/dd1.txt 2>&1
$PY -c "from tools.cli import main; main()" sim ee-dd --seed 2 --duration 20 --out $OUT/dd2 > $OUT/dd2.txt 2>&1
$PY -c "from tools.cli import main; main()" bench coverage --seeds 0,1 --duration 20 --processes 1 --json > $OUT/cov.json 2>$OUT/cov.err
$PY -c "from tools.cli import main; main()" bench ground --seeds 2 --duration 60 > $OUT/ground.txt 2>&1
echo done > $OUT/done
