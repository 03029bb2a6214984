#!/bin/bash
# pair.sh reps tag dirA dirB : run A and B side by side
reps=$1; tag=$2; A=$3; B=$4
for i in $(seq 1 $reps); do
  /tmp/ev-runs/bench2.sh $A /tmp/ev-runs/$tag-A-$i.out & p1=$!
  /tmp/ev-runs/bench2.sh $B /tmp/ev-runs/$tag-B-$i.out & p2=$!
  wait $p1 $p2
done
