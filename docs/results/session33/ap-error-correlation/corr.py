"""Are two robots' AP errors correlated? Per run folder (lockstep, drawn truth), every tick >= the
warm-up and every pair of robots: each robot's AP error in the world frame, e = start + R a - ap,
and its covariance R S R^T. Prints, pooled over runs: the mean squared Mahalanobis distance of one
robot's error (2 is calibrated), of the pair's difference under Eq. 11's independence (2 is
calibrated), the share of differences inside the independent 95 % region, and the correlation of
the two robots' whitened errors (0 if independent).

usage: corr.py RUN_DIR...   (each holding scenario.yaml, truth.csv, ap_estimates.csv)"""
import csv
import itertools
import sys
from pathlib import Path

import numpy as np

from swarm.frames import frame_to_world
from swarm.scenario import load_scenario

CHI2_95_2D = 5.991


def errors(run: Path) -> dict[tuple[int, str], tuple[np.ndarray, np.ndarray]]:
    sc = load_scenario(run / "scenario.yaml")
    ap = np.array(sc.access_points[0].position, float)
    start = {r["robot"]: (float(r["x"]), float(r["y"]), float(r["theta"]))
             for r in csv.DictReader(open(run / "truth.csv")) if r["tick"] == "0"}
    out = {}
    for r in csv.DictReader(open(run / "ap_estimates.csv")):
        t = int(r["tick"])
        if t < sc.metrics.warmup_ticks or r["ap"] != sc.access_points[0].id:
            continue
        s = start[r["robot"]]
        c, sn = np.cos(s[2]), np.sin(s[2])
        R = np.array([[c, -sn], [sn, c]])
        S = np.array([[float(r["cov_xx"]), float(r["cov_xy"])], [float(r["cov_xy"]), float(r["cov_yy"])]])
        e = frame_to_world(s, [float(r["x"]), float(r["y"])]) - ap
        out[(t, r["robot"])] = (e, R @ S @ R.T)
    return out


def main(runs: list[Path]) -> None:
    one, diff, inside, zz, size = [], [], [], [], []
    for run in runs:
        e = errors(run)
        robots = sorted({k[1] for k in e})
        for t in sorted({k[0] for k in e}):
            for a in range(len(robots)):
                i = (t, robots[a])
                if i not in e:
                    continue
                ei, Ci = e[i]
                one.append(float(ei @ np.linalg.solve(Ci, ei)))
                size.append(float(np.linalg.det(Ci)) ** 0.25)
                for b in range(a + 1, len(robots)):
                    j = (t, robots[b])
                    if j not in e:
                        continue
                    ej, Cj = e[j]
                    d = ei - ej
                    m = float(d @ np.linalg.solve(Ci + Cj, d))
                    diff.append(m)
                    inside.append(m <= CHI2_95_2D)
                    zi = np.linalg.solve(np.linalg.cholesky(Ci), ei)
                    zj = np.linalg.solve(np.linalg.cholesky(Cj), ej)
                    zz.append(float(zi @ zj) / 2.0)
    print(f"runs {len(runs)}  one robot: mean d2 {np.mean(one):.2f}  "
          f"pair difference (independent): mean d2 {np.mean(diff):.2f}, inside 95 % {np.mean(inside):.3f}  "
          f"whitened correlation {np.mean(zz):.2f}")
    # one robot's calibration by the size of its posterior (std, m: det^(1/4)), in quartiles
    one_a, size_a = np.array(one), np.array(size)
    edges = np.quantile(size_a, [0.0, 0.25, 0.5, 0.75, 1.0])
    cells = []
    for lo, hi in itertools.pairwise(edges):
        m = (size_a >= lo) & (size_a <= hi)
        cells.append(f"std {lo:.2f}-{hi:.2f} m: mean d2 {one_a[m].mean():.2f}, inside 95 % {np.mean(one_a[m] <= CHI2_95_2D):.3f}")
    print("    by size: " + " | ".join(cells))


if __name__ == "__main__":
    main([Path(p) for p in sys.argv[1:]])
