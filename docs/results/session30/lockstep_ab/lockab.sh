#!/bin/bash
# lockab.sh OUT scen:seed ... : old (/work/main) vs new (/work/opt), alternating, CPU seconds
out=$1; shift; mkdir -p $out
for spec in "$@"; do
  sc=${spec%%:*}; s=${spec##*:}
  for t in main opt; do
    d=$out/$t-$sc-s$s; rm -rf $d
    (cd /work/$t && PYTHONPATH=/work/$t /usr/bin/time -f "%U %S %M" -o $d.time .venv/bin/python -m swarm.experiments.offline scenarios/$sc.yaml $d seed=$s > $d.log 2>&1)
  done
done
python3 - $out "$@" <<'P'
import json, sys
out = sys.argv[1]
print("| scenario | seed | CPU s old / new | ratio | rel. RMSE old / new | last 10 % old / new | AP cov old / new | rel cov old / new |")
print("|---|---|---|---|---|---|---|---|")
for spec in sys.argv[2:]:
    sc, s = spec.split(":")
    r = {}
    for t in ("main", "opt"):
        u, sy, m = open(f"{out}/{t}-{sc}-s{s}.time").read().split()
        j = json.load(open(f"{out}/{t}-{sc}-s{s}/summary.json"))
        r[t] = (float(u) + float(sy), j)
    a, b = r["main"], r["opt"]
    f = lambda k: f"{a[1][k]:.4f} / {b[1][k]:.4f}"
    print(f"| {sc} | {s} | {a[0]:.1f} / {b[0]:.1f} | {a[0]/b[0]:.2f}x | {f('rel_rmse_m')} | {f('rel_rmse_final_m')} | {f('ap_coverage95')} | {f('rel_coverage95')} |")
P
