#!/bin/bash
# ab.sh REPS SEEDS... : interleaved real-time 3-robot runs, base (/work/main) vs cap lifted (/tmp/wt)
reps=$1; shift
for r in $(seq 1 $reps); do for s in "$@"; do
  for v in base new; do
    out=/tmp/rt/${PREFIX}$v-s$s-r$r
    [ -f $out/summary.json ] && continue
    if [ $v = base ]; then root=${BASE:-/work/main}; else root=/tmp/wt; fi
    (cd $root && PYTHONPATH=$root /work/main/.venv/bin/python -m swarm.cli run scenarios/paper_3robots.yaml --set clock=realtime --set seed=$s ${EXTRA} --quiet --out $out > $out.log 2>&1)
    python3 -c "
import json,sys; s=json.load(open('$out/summary.json')); print('${PREFIX}$v', $s, $r, round(s['rel_rmse_m'],3), round(s.get('rel_rmse_final_m',0),3), s.get('overruns'), s.get('rel_coverage95'), round(sum(v for k,v in s['cpu_s'].items() if k.startswith('agent'))/3,2))"
  done
done; done
