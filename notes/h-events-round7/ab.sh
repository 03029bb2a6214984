#!/bin/bash
# ab.sh reps tag treeA treeB "argsB": main's tree (A, the command as given) and ours (B, with argsB), alternating
reps=$1; tag=$2; A=$3; B=$4; ARGS_B=$5
for i in $(seq 1 $reps); do
  /tmp/ev7-rt/bench.sh $A /tmp/ev7-runs/$tag-A-$i.out
  /tmp/ev7-rt/bench.sh $B /tmp/ev7-runs/$tag-B-$i.out $ARGS_B
done
