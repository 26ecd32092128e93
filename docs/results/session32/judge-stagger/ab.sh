#!/bin/bash
# interleaved A/B 50-robot real-time runs: old (worktree) vs new (main)
for s in "$@"; do
  for v in old new; do
    d=/tmp/ab-$v-$s; rm -rf $d
    if [ $v = old ]; then cd /tmp/wt-old; export PYTHONPATH=/tmp/wt-old; else cd /work/main; unset PYTHONPATH; fi
    /work/main/.venv/bin/python -m swarm.cli run scenarios/scale_10x10_50robots.yaml --set clock=realtime --set seed=$s --quiet --out $d > $d.log 2>&1
    sleep 5
    cd /work/main; PYTHONPATH=/work/main /work/main/.venv/bin/python docs/results/scale50/summarize.py $d > $d.json 2>&1
  done
done
