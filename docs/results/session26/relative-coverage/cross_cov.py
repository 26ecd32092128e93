"""Offline probe (session 26): Eq. 11's covariance with the shared arena prior's cross-covariance
subtracted (``A_i Sigma_a A_j^T``, ``A = S Pi^-1`` capped at 1 in the prior's metric), against the
agent's own. Run from the repository root: cross_cov.py SCENARIO SEEDS [--drawn] -> one JSON line
per seed (coverage before / after, mean squared Mahalanobis distance, median area ratio)."""
import json, math, sys
from pathlib import Path
import numpy as np
sys.path.insert(0, str(Path(__file__).parent))
from joint import scenarios, sqrtm2  # noqa: E402
from agents.estimation.relative import inside95
from swarm.experiments.offline import simulate
from swarm.frames import to_frame

def shrink(S, P):
    h, hi = sqrtm2(P)
    M = hi @ S @ hi
    w, V = np.linalg.eigh(0.5 * (M + M.T))
    M = (V * np.clip(w, 0.0, 1.0)) @ V.T
    return h @ M @ hi

for seed, sc in scenarios():
    cap = {}
    def on_tick(t, cores):
        for rid, c in cores.items():
            box = c.estimator._box()
            Pi = box.moments().cov
            ch, sh = np.cos(box.heading), np.sin(box.heading)
            R = np.array([[ch, -sh], [sh, ch]])
            Sa = R @ np.diag(box.half ** 2 / 3.0) @ R.T
            fx = {a: np.array(f.cov2, float) for a, f in c.fixes.items() if f.ready}
            cap[(t, rid)] = (Pi, Sa, fx)
    run = simulate(sc, None, on_tick=on_tick)
    truth = {(tr.tick, r): (p.x, p.y, p.theta) for tr in run.truth for r, p in tr.robots.items()}
    start = {r: truth[(0, r)] for r in sc.robots.ids}
    warm = sc.metrics.warmup_ticks
    old, new, half, errs = [], [], [], []
    d2o, d2n, ar = [], [], []
    for e in run.estimates:
        t, i = e.tick, e.robot
        if t < warm or (t, i) not in cap:
            continue
        Pi_i, Sa, fi = cap[(t, i)]
        for j, nb in e.neighbors.items():
            if (t, j) not in truth or (t, j) not in cap:
                continue
            tx, ty = to_frame(start[i], truth[(t, j)][0], truth[(t, j)][1])
            dx, dy = nb.x - tx, nb.y - ty
            C = np.array(nb.cov, float)
            Pi_j, _, fj = cap[(t, j)]
            X = np.zeros((2, 2))
            dth = start[j][2] - start[i][2]
            Rj = np.array([[math.cos(dth), -math.sin(dth)], [math.sin(dth), math.cos(dth)]])
            for a in fi.keys() & fj.keys():
                Si, Sj = fi[a], Rj @ fj[a] @ Rj.T
                Ai, Aj = shrink(Si, Pi_i), shrink(Sj, Rj @ Pi_j @ Rj.T)
                X = Ai @ Sa @ Aj.T
                break
            Cn = C - X - X.T
            if np.linalg.eigvalsh(Cn).min() <= 0:
                Cn = C  # fall back
            old.append(inside95(dx, dy, C[0, 0], C[0, 1], C[1, 1]))
            new.append(inside95(dx, dy, Cn[0, 0], Cn[0, 1], Cn[1, 1]))
            errs.append(math.hypot(dx, dy))
            from agents.estimation.relative import mahalanobis2
            d2o.append(mahalanobis2(dx, dy, C[0,0], C[0,1], C[1,1])); d2n.append(mahalanobis2(dx, dy, Cn[0,0], Cn[0,1], Cn[1,1])); ar.append(math.sqrt(np.linalg.det(Cn)/np.linalg.det(C)))
    print(json.dumps({"scen": sc.name, "seed": seed, "n": len(old), "rel_cov_old": round(float(np.mean(old)), 4),
                      "rel_cov_new": round(float(np.mean(new)), 4), "d2_old": round(float(np.mean(d2o)),3), "d2_new": round(float(np.mean(d2n)),3), "area": round(float(np.median(ar)),3), "rmse": round(float(np.sqrt(np.mean(np.square(errs)))), 3)}), flush=True)
