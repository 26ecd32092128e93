"""Offline probe (session 26): the relative position's 95 % region from both robots' AP grid posteriors, with
the shared arena prior's dependence (joint) or without it (shape only), against Eq. 11's ellipse.
Run from the repository root: joint.py SCENARIO SEEDS [--drawn] -> one JSON line per seed (coverage of
each region; relative RMSE of Eq. 11 and of the joint posterior's own mean). The grid posterior of
the heaviest residual model is mapped affinely onto the reported fix (mean and covariance)."""
import json, math, sys
from pathlib import Path
import numpy as np
from agents.estimation.relative import inside95
from swarm.experiments.bench_runs import drawn_truth
from swarm.experiments.offline import simulate
from swarm.frames import to_frame
from swarm.scenario import load_scenario

Q95 = 5.991464547107979
EVERY = 3

def sqrtm2(P):
    w, V = np.linalg.eigh(0.5 * (P + P.T))
    w = np.maximum(w, 1e-18)
    return (V * np.sqrt(w)) @ V.T, (V / np.sqrt(w)) @ V.T

def wquant(d2, w, q):
    o = np.argsort(d2)
    return float(d2[o][min(int(np.searchsorted(np.cumsum(w[o]), q)), len(w) - 1)])

def cloud(core, ap):
    fit = core.estimator.bayes.get(ap)
    f = core.fixes.get(ap)
    if fit is None or f is None or not f.ready or not fit.posterior.levels:
        return None
    lv = fit.posterior.levels[-1]
    gx, gy = np.meshgrid(lv.xs, lv.ys)
    C = np.column_stack([gx.ravel(), gy.ravel()])
    w = lv.weights.ravel().astype(float)
    o = np.argsort(-w)
    n = int(np.searchsorted(np.cumsum(w[o]), 0.999)) + 1
    C, w = C[o[:n]], w[o[:n]] / w[o[:n]].sum()
    cell = np.array([lv.xs[1] - lv.xs[0], lv.ys[1] - lv.ys[0]])
    m = w @ C
    d = C - m
    M = (w[:, None] * d).T @ d + np.diag(cell ** 2 / 12.0)
    k = 1.0
    if 1.0 / float(np.sum(w * w)) >= 50.0:
        m2 = np.einsum("ni,ij,nj->n", d, np.linalg.inv(M), d)
        k = float(np.clip(wquant(m2, w, 0.95) / Q95, 0.25, 4.0))
    P_rep = np.array(f.cov2, float)
    h_rep, _ = sqrtm2(P_rep)
    _, hi_g = sqrtm2(k * M)
    T = h_rep @ hi_g
    Cm = np.array([f.x, f.y]) + d @ T.T
    box = core.estimator._box()
    return Cm, w, box._local(C), box.half.copy(), box.start_half.copy()

def dependence(ui, uj, h, Si, Sj):
    rho = np.ones((len(ui), len(uj)))
    for ax in range(2):
        a, b = ui[:, ax][:, None], uj[:, ax][None, :]
        hh, si, sj = h[ax], max(Si[ax], 1e-9), max(Sj[ax], 1e-9)
        lo = np.maximum(np.maximum(-hh, a - si), b - sj)
        hi = np.minimum(np.minimum(hh, a + si), b + sj)
        joint = np.clip(hi - lo, 0, None) / (8 * hh * si * sj)
        mi = np.clip(np.minimum(hh, a + si) - np.maximum(-hh, a - si), 0, None) / (4 * hh * si)
        mj = np.clip(np.minimum(hh, b + sj) - np.maximum(-hh, b - sj), 0, None) / (4 * hh * sj)
        with np.errstate(divide="ignore", invalid="ignore"):
            rho *= np.where(mi * mj > 0, joint / (mi * mj), 0.0)
    return rho

def region(ci, cj, R, pj, rhat, dep):
    Ci, wi, ui, h, Si = ci
    Cj, wj, uj, _, Sj = cj
    W = wi[:, None] * wj[None, :]
    if dep:
        W = W * dependence(ui, uj, h, Si, Sj)
    W = W.ravel()
    if W.sum() <= 0:
        return None
    W /= W.sum()
    r = (Ci[:, None, :] + (pj - Cj)[None, :, :] @ R.T).reshape(-1, 2)
    D = r - rhat
    S = (W[:, None] * D).T @ D
    d2 = np.einsum("ni,ij,nj->n", D, np.linalg.inv(S), D)
    return wquant(d2, W, 0.95) / Q95 * S, (W @ r)

def scenarios():
    """``(seed, scenario)`` for the command line ``SCENARIO SEEDS [--drawn]`` (--drawn: each seed
    draws its AP and exponent, as the calibration bench does)."""
    scen, seeds = Path(sys.argv[1]), [int(s) for s in sys.argv[2].split(",")]
    for seed in seeds:
        sets = [f"seed={seed}"]
        if "--drawn" in sys.argv[3:]:
            sets += drawn_truth(load_scenario(scen, sets), seed)
        yield seed, load_scenario(scen, sets)


def main() -> None:
    for seed, sc in scenarios():
        warm = sc.metrics.warmup_ticks
        ap0 = sc.access_points[0].id
        clouds = {}
        def on_tick(t, cores):
            if t >= warm and t % EVERY == 0:
                for rid, c in cores.items():
                    clouds[(t, rid)] = cloud(c, ap0)
        run = simulate(sc, None, on_tick=on_tick)
        truth = {(tr.tick, r): (p.x, p.y, p.theta) for tr in run.truth for r, p in tr.robots.items()}
        start = {r: truth[(0, r)] for r in sc.robots.ids}
        res = {k: [] for k in ("eq11", "shape", "joint", "joint_mean")}
        err_eq11, err_jm = [], []
        for e in run.estimates:
            t, i = e.tick, e.robot
            if (t, i) not in clouds or clouds[(t, i)] is None:
                continue
            for j, nb in e.neighbors.items():
                cj = clouds.get((t, j))
                if cj is None:
                    continue
                tx, ty = to_frame(start[i], truth[(t, j)][0], truth[(t, j)][1])
                pj = np.array(to_frame(start[j], truth[(t, j)][0], truth[(t, j)][1]))
                th = start[j][2] - start[i][2]
                R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
                rhat = np.array([nb.x, nb.y])
                dx, dy = nb.x - tx, nb.y - ty
                C = np.array(nb.cov, float)
                res["eq11"].append(inside95(dx, dy, C[0, 0], C[0, 1], C[1, 1]))
                for name, dep in (("shape", False), ("joint", True)):
                    out = region(clouds[(t, i)], cj, R, pj, rhat, dep)
                    if out is None:
                        res[name].append(False)
                        continue
                    S, mean = out
                    res[name].append(inside95(dx, dy, S[0, 0], S[0, 1], S[1, 1]))
                    if dep:
                        out2 = region(clouds[(t, i)], cj, R, pj, mean, True)
                        S2 = out2[0]
                        ex, ey = mean[0] - tx, mean[1] - ty
                        res["joint_mean"].append(inside95(ex, ey, S2[0, 0], S2[0, 1], S2[1, 1]))
                        err_jm.append(math.hypot(ex, ey))
                err_eq11.append(math.hypot(dx, dy))
        rec = {"scen": sc.name, "seed": seed, "n": len(res["eq11"])}
        rec |= {k: round(float(np.mean(v)), 4) for k, v in res.items()}
        rec |= {"rmse_eq11": round(float(np.sqrt(np.mean(np.square(err_eq11)))), 3),
                "rmse_joint_mean": round(float(np.sqrt(np.mean(np.square(err_jm)))), 3)}
        print(json.dumps(rec), flush=True)


if __name__ == "__main__":
    main()
