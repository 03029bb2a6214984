#!/bin/bash
# abc.sh reps tag dir... : one run of each dir in turn, reps times, at $NICE
reps=$1; tag=$2; shift 2
for i in $(seq 1 $reps); do
  n=0
  for d in "$@"; do n=$((n+1)); /tmp/ev5-trace/bench.sh $d /tmp/ev5-runs/$tag-$n-$i.out -; done
done
