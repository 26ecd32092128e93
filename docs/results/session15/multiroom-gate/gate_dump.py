"""Per robot, per change of its RBF fit: tick, RBF length/std, gate, Matern weight, AP error, maha^2.

    PYTHONPATH=. .venv/bin/python docs/results/session15/multiroom-gate/gate_dump.py scenarios/multiroom.yaml SEED

writes /tmp/s15/gate-<scenario>-<seed>.json (RESULTS section 0, session 15).
"""
import json, math, sys
import numpy as np
from swarm.scenario import load_scenario
from swarm.experiments.offline import simulate
from agents.estimator import room_scale_field
from swarm.frames import to_frame

scen, seed = sys.argv[1], sys.argv[2]
extra = sys.argv[3:]
sc = load_scenario(scen, [f"seed={seed}", *extra])
rows = []
last = {}
def grab(tick, cores):
    for rid, c in cores.items():
        est = c.estimator
        for ap, fit in est.bayes.items():
            key = (rid, ap)
            h = fit.hypers
            sig = (tuple(round(x.length, 4) for x in h), fit.weights)
            if last.get(key) == sig:
                continue
            last[key] = sig
            f = c.fixes.get(ap)
            rows.append(dict(t=tick, r=rid, ap=ap, rbf_len=h[0].length, rbf_std=math.sqrt(h[0].signal_var),
                             gate=room_scale_field(est.cfg.residuals, h), w=list(fit.weights),
                             fx=None if f is None else (f.x, f.y), cov=None if f is None else (f.cov if f.cov is not None else (f.var, 0.0, f.var))))
run = simulate(sc, on_tick=grab)
t0 = run.truth[0]
for r in rows:
    st = t0.robots[r["r"]]
    apw = t0.access_points[r["ap"]]
    tx, ty = to_frame((st.x, st.y, st.theta), apw.x, apw.y)
    r["truth"] = (tx, ty)
    if r["fx"] is not None:
        dx, dy = r["fx"][0] - tx, r["fx"][1] - ty
        a, b, d = r["cov"]
        det = a * d - b * b
        r["err"] = math.hypot(dx, dy)
        r["maha2"] = (d * dx * dx - 2 * b * dx * dy + a * dy * dy) / det if det > 0 else float("nan")
json.dump(rows, open(f"/tmp/s15/gate-{sc.name}-{seed}.json", "w"))
print(len(rows))
