import csv, math, sys
from pathlib import Path
from swarm.frames import to_frame
from swarm.scenario import load_scenario
run = Path(sys.argv[1]); sc = load_scenario(run / 'scenario.yaml')
start = {}
for r in csv.DictReader(open(run / 'truth.csv')):
    if r['tick'] == '0': start[r['robot']] = (float(r['x']), float(r['y']), float(r['theta']))
ap = {a.id: a.position for a in sc.access_points}
rows = {}
for r in csv.DictReader(open(run / 'ap_estimates.csv')):
    t = int(r['tick'])
    tx, ty = to_frame(start[r['robot']], *ap[r['ap']])
    dx, dy = float(r['x']) - tx, float(r['y']) - ty
    cxx, cxy, cyy = float(r['cov_xx']), float(r['cov_xy']), float(r['cov_yy'])
    det = cxx * cyy - cxy * cxy
    m2 = (cyy * dx * dx - 2 * cxy * dx * dy + cxx * dy * dy) / det
    rows.setdefault((r['robot'], r['ap']), []).append((t, math.hypot(dx, dy), math.sqrt(float(r['var'])), m2))
step = int(sys.argv[2]) if len(sys.argv) > 2 else 30
for k, v in sorted(rows.items()):
    print(k, ' '.join(f"{t}:{e:.2f}/{s:.2f}/{m:.0f}" for t, e, s, m in v if t % step < 5))
