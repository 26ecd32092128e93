"""Offline probe (session 26): the channel-prior oracle (the exact AP posterior of a robot told
everything but the channel, swarm/experiments/oracle.py) with three relative regions: Eq. 11's
ellipse (the two posteriors' covariances summed), the 95 % region of the two grid posteriors
convolved (shape, independent), and the same with the shared arena prior's dependence (joint).
oracle_joint.py SCENARIO SEEDS [--drawn]; run from the repository root (imports joint.py beside it)."""
import json, math, sys, tempfile
from pathlib import Path
import numpy as np
sys.path.insert(0, str(Path(__file__).parent))
from joint import region, scenarios  # noqa: E402
from agents.estimation.ap_posterior import BASE_PRIOR, ap_posterior, arena_prior
from agents.estimation.relative import FrameView, inside95, locate_neighbor
from swarm.experiments.offline import simulate
from swarm.experiments.oracle import _noise, load_samples
from swarm.frames import to_frame

EVERY = 10
for seed, sc in scenarios():
    out = Path(tempfile.mkdtemp())
    simulate(sc, out)
    samples, truth = load_samples(out, sc)
    start = {r: truth[(0, r)] for r in sc.robots.ids}
    ap = sc.access_points[0]
    arena = np.array([sc.arena.width, sc.arena.height])
    clouds, fixes, odom = {}, {}, {}
    ap_in = []
    for rid in sc.robots.ids:
        s = samples[(rid, ap.id)]
        true_c = np.array(to_frame(start[rid], *ap.position))
        for t in range(sc.metrics.warmup_ticks, sc.ticks, EVERY):
            n = int(np.searchsorted(s.ticks, t, side="right"))
            box = arena_prior(arena, start[rid][2], np.vstack([np.zeros((1, 2)), s.odom[:n]]))
            post = ap_posterior(s.odom[:n], s.rssi[:n], _noise(sc, s, n), box, BASE_PRIOR,
                                grid=sc.agent.hgp.grid, levels=sc.agent.hgp.levels, model_choice=False)
            lv = post.levels[-1]
            gx, gy = np.meshgrid(lv.xs, lv.ys)
            C = np.column_stack([gx.ravel(), gy.ravel()])
            w = lv.weights.ravel()
            o = np.argsort(-w)
            k = int(np.searchsorted(np.cumsum(w[o]), 0.999)) + 1
            C, w = C[o[:k]], w[o[:k]] / w[o[:k]].sum()
            clouds[(t, rid)] = (C, w, box._local(C), box.half.copy(), box.start_half.copy())
            fixes[(t, rid)] = (post.mean, post.cov)
            odom[(t, rid)] = s.odom[n - 1]
            d = post.mean - true_c
            ap_in.append(inside95(d[0], d[1], post.cov[0, 0], post.cov[0, 1], post.cov[1, 1]))
    res = {k: [] for k in ("eq11", "shape", "joint", "joint_mean")}
    e11, ejm = [], []
    for (t, i) in list(clouds):
        for j in sc.robots.ids:
            if j == i:
                continue
            me = FrameView({ap.id: (tuple(fixes[(t, i)][0]), fixes[(t, i)][1])}, (0.0, 0.0), start[i][2])
            peer = FrameView({ap.id: (tuple(fixes[(t, j)][0]), fixes[(t, j)][1])}, tuple(odom[(t, j)]), start[j][2])
            fix = locate_neighbor(me, peer)
            tx, ty = to_frame(start[i], *truth[(t, j)][:2])
            dx, dy = fix.position[0] - tx, fix.position[1] - ty
            res["eq11"].append(inside95(dx, dy, fix.cov[0][0], fix.cov[0][1], fix.cov[1][1]))
            e11.append(math.hypot(dx, dy))
            th = start[j][2] - start[i][2]
            R = np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
            rhat = np.array(fix.position)
            for name, dep in (("shape", False), ("joint", True)):
                S, mean = region(clouds[(t, i)], clouds[(t, j)], R, np.asarray(odom[(t, j)]), rhat, dep)
                res[name].append(inside95(dx, dy, S[0, 0], S[0, 1], S[1, 1]))
                if dep:
                    S2, _ = region(clouds[(t, i)], clouds[(t, j)], R, np.asarray(odom[(t, j)]), mean, True)
                    ex, ey = mean[0] - tx, mean[1] - ty
                    res["joint_mean"].append(inside95(ex, ey, S2[0, 0], S2[0, 1], S2[1, 1]))
                    ejm.append(math.hypot(ex, ey))
    rec = {"scen": sc.name, "seed": seed, "n": len(res["eq11"]), "ap": round(float(np.mean(ap_in)), 4)}
    rec |= {k: round(float(np.mean(v)), 4) for k, v in res.items()}
    rec |= {"rmse_eq11": round(float(np.sqrt(np.mean(np.square(e11)))), 3),
            "rmse_joint_mean": round(float(np.sqrt(np.mean(np.square(ejm)))), 3)}
    print(json.dumps(rec), flush=True)
