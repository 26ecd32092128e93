#!/bin/bash
# interleaved A/B 3-robot real-time runs (paper_3robots): old (worktree) vs new (main)
for rep in 1 2; do for s in 4 5; do
  for v in old new; do
    d=/tmp/ab3-$v-$s-$rep; rm -rf $d
    if [ $v = old ]; then cd /tmp/wt-old; export PYTHONPATH=/tmp/wt-old; else cd /work/main; unset PYTHONPATH; fi
    /work/main/.venv/bin/python -m swarm.cli run scenarios/paper_3robots.yaml --set clock=realtime --set seed=$s --quiet --out $d > $d.log 2>&1
    python3 -c "import json;print('$v seed $s rep $rep', round(json.load(open('$d/summary.json'))['rel_rmse_m'],3))"
  done
done; done
