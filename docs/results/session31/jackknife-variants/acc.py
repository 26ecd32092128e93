import sys, json
from pathlib import Path
from swarm.experiments.offline import run_folder
from swarm.experiments.bench_runs import drawn_truth
from swarm.scenario import load_scenario
from swarm.heap import keep_large_blocks
keep_large_blocks()
scen, seed, out = sys.argv[1], int(sys.argv[2]), Path(sys.argv[3])
draw = len(sys.argv) > 4 and sys.argv[4] == 'draw'
sc0 = load_scenario(Path(scen))
sc = load_scenario(Path(scen), [f"seed={seed}", *(drawn_truth(sc0, seed) if draw else [])])
if not (out / "summary.json").exists():
    run_folder(sc, out)
s = json.load(open(out / "summary.json"))
print(out.name, round(s['rel_rmse_m'], 4), round(s['rel_rmse_final_m'], 4), round(s['ap_coverage95'], 4), round(s['rel_coverage95'], 4), flush=True)
