#!/bin/bash
# usage: ab3.sh OUTDIR TREE_A TREE_B seeds...
source /work/main/.venv/bin/activate
out=$1; a=$2; b=$3; shift 3
mkdir -p $out
for s in "$@"; do
  for v in $a $b; do
    d=$out/$v-s$s; rm -rf $d
    (cd /work/$v && PYTHONPATH=/work/$v swarm run scenarios/scale_10x10_50robots.yaml --set clock=realtime --set seed=$s --quiet --out $d > $d.log 2>&1)
    (cd /work/$v && PYTHONPATH=/work/$v python docs/results/scale50/summarize.py $d > $d.json 2>&1)
  done
done
echo done > $out/DONE
