"""World-frame AP error correlation across robots, and relative coverage, from a run folder."""
import csv, math, sys
from collections import defaultdict
from pathlib import Path
import numpy as np
from swarm.frames import to_frame
from swarm.scenario import load_scenario
def main(run):
    run = Path(run); sc = load_scenario(run / 'scenario.yaml')
    start = {}
    for r in csv.DictReader(open(run / 'truth.csv')):
        if r['tick'] == '0': start[r['robot']] = (float(r['x']), float(r['y']), float(r['theta']))
    ap = {a.id: a.position for a in sc.access_points}
    E = defaultdict(dict)  # (tick, ap) -> robot -> (world err vec, world cov)
    for r in csv.DictReader(open(run / 'ap_estimates.csv')):
        t = int(r['tick'])
        if t < 30: continue
        th = start[r['robot']][2]
        tx, ty = to_frame(start[r['robot']], *ap[r['ap']])
        e = np.array([float(r['x']) - tx, float(r['y']) - ty])
        c, s = math.cos(th), math.sin(th); R = np.array([[c, -s], [s, c]])
        C = np.array([[float(r['cov_xx']), float(r['cov_xy'])], [float(r['cov_xy']), float(r['cov_yy'])]])
        E[(t, r['ap'])][r['robot']] = (R @ e, R @ C @ R.T)
    diff, summ, rep, cin, cin_ind = [], [], [], 0, 0
    n = 0
    for key, d in E.items():
        rs = sorted(d)
        for i in range(len(rs)):
            for j in range(i + 1, len(rs)):
                ei, Ci = d[rs[i]]; ej, Cj = d[rs[j]]
                dd = ei - ej
                diff.append(dd @ dd); summ.append(ei @ ei + ej @ ej); rep.append(np.trace(Ci + Cj))
                S = Ci + Cj
                m2 = dd @ np.linalg.solve(S, dd)
                cin += m2 <= 5.991; n += 1
    print(f"{run.name}: mean|ei-ej|^2 / mean(|ei|^2+|ej|^2) = {np.mean(diff)/np.mean(summ):.3f}; "
          f"reported tr(Si+Sj) / mean|ei-ej|^2 = {np.mean(rep)/np.mean(diff):.2f}; AP-diff coverage {cin/n:.3f}")
for r in sys.argv[1:]: main(r)
