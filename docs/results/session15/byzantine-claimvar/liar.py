"""The byzantine AP +3 m run of one seed: each robot's own AP variance over the run (RESULTS 13, session 15):

    PYTHONPATH=. .venv/bin/python docs/results/session15/byzantine-claimvar/liar.py SEED
"""
import sys, math
from swarm.scenario import load_scenario
from swarm.experiments.offline import simulate
seed = sys.argv[1]
sc = load_scenario("scenarios/byzantine.yaml", [f"seed={seed}", "faults.byzantine.robot=r4", "faults.byzantine.ap_offset_m=3.0"])
vars_ = {r: [] for r in sc.robots.ids}
def grab(tick, cores):
    for rid, c in cores.items():
        f = c.fixes.get("ap0")
        if f is not None and f.ready:
            vars_[rid].append(f.var)
run = simulate(sc, on_tick=grab)
print(seed, "suspects", run.suspects)
for rid, v in vars_.items():
    if v:
        q = sorted(v)
        print(" ", rid, "min var", round(q[0], 3), "p25", round(q[len(q)//4], 3), "median", round(q[len(q)//2], 3), "share<=0.25", round(sum(x <= 0.25 for x in v)/len(v), 2), "share<=0.5", round(sum(x <= 0.5 for x in v)/len(v), 2))
