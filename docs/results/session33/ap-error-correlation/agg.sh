#!/bin/bash
# per (jackknife scale, noise): corr.py's line plus summary.json coverage and RMSE means
cd /work/main
for tag in "d" "j0-d" "j1-d"; do for n in 1 4 8; do
  dirs=$(ls -d /tmp/corr/${tag}$n-s*/ 2>/dev/null); [ -z "$dirs" ] && continue
  cov=$(python3 -c "
import json,sys
s=[json.load(open(d+'summary.json')) for d in sys.argv[1:]]
m=lambda k: sum(x[k] for x in s)/len(s)
print('AP cov %.3f rel cov %.3f rel RMSE %.3f AP ALE %.3f' % (m('ap_coverage95'), m('rel_coverage95'), m('rel_rmse_m'), m('ap_ale_mean_m')))" $dirs)
  echo "$tag $n dB | $cov | $(PYTHONPATH=. .venv/bin/python docs/results/session33/ap-error-correlation/corr.py $dirs)"
done; done
