#!/bin/bash
# alt.sh reps tag dirA dirB [trace]: base then branch, alternating
reps=$1; tag=$2; A=$3; B=$4; tr=$5
for i in $(seq 1 $reps); do
  if [ -n "$tr" ]; then ta=/tmp/ev6-runs/$tag-A-$i; tb=/tmp/ev6-runs/$tag-B-$i; else ta=-; tb=-; fi
  /tmp/ev6-trace/bench.sh $A /tmp/ev6-runs/$tag-A-$i.out $ta
  /tmp/ev6-trace/bench.sh $B /tmp/ev6-runs/$tag-B-$i.out $tb
done
