#!/bin/bash
# alt_rt.sh reps tag tree: the same tree without (A) and with (B) SCHED_RR 10 for the loop thread, alternating
reps=$1; tag=$2; T=$3
for i in $(seq 1 $reps); do
  XP=:/tmp/ev7-rt /tmp/ev7-rt/bench.sh $T /tmp/ev7-runs/$tag-A-$i.out
  EV7_RT=10 XP=:/tmp/ev7-rt /tmp/ev7-rt/bench.sh $T /tmp/ev7-runs/$tag-B-$i.out
done
