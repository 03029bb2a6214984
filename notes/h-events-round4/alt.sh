#!/bin/bash
# alt.sh reps tag dirA dirB [nice]: A then B, alternating
reps=$1; tag=$2; A=$3; B=$4; n=${5:-0}
for i in $(seq 1 $reps); do
  nice -n $n /tmp/ev-runs/bench2.sh $A /tmp/ev-runs/$tag-A-$i.out
  nice -n $n /tmp/ev-runs/bench2.sh $B /tmp/ev-runs/$tag-B-$i.out
done
