#!/bin/bash
# needs a worktree of the session's code at /tmp/wt with refit_idle.patch applied (env SWARM_REFIT_IDLE, SWARM_BUSY)
# 10 robots RT, seeds 3 and 5, 2x2: scheduling class (nice 5 / idle) x REFIT_BUSY_TARGET (0.7 / 0.9)
cd /tmp/wt
for r in 1 2; do for s in 3 5; do for v in "nice 0.7" "idle 0.7" "nice 0.9" "idle 0.9"; do
  set -- $v; cls=$1; busy=$2; out=/tmp/gil/$cls-$busy-s$s-r$r
  [ -f $out/summary.json ] && continue
  idle=""; [ $cls = idle ] && idle=1
  SWARM_REFIT_IDLE=$idle SWARM_BUSY=$busy PYTHONPATH=/tmp/wt /work/main/.venv/bin/python -m swarm.cli run scenarios/scale_6x5_10robots.yaml --set clock=realtime --set seed=$s --quiet --out $out > $out.log 2>&1
  python3 -c "
import json; s=json.load(open('$out/summary.json')); n=s['ticks']*s['robots']
print('$cls $busy s$s r$r rel %.3f skipped %.2f%% cov %.3f' % (s['rel_rmse_m'], 100*sum(json.load(open('$out/logs/agent-r%d.stats.json' % k))['skipped_ticks'] for k in range(s['robots']))/n, s['rel_coverage95']))"
done; done; done
