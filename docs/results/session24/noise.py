import sys, json, shutil
sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
from pathlib import Path
import patch
from swarm.scenario import load_scenario
from swarm.experiments.offline import simulate
from swarm.evaluation import evaluate
from swarm.experiments.bench_runs import drawn_truth
variant, levels, seeds = sys.argv[1], sys.argv[2].split(","), [int(s) for s in sys.argv[3].split(",")]
patch.apply(variant)
for lv in levels:
    path = Path(f"scenarios/paper_noise_{lv}db.yaml")
    for s in seeds:
        sc0 = load_scenario(path, [f"seed={s}"])
        sc = load_scenario(path, [f"seed={s}", *drawn_truth(sc0, s)])
        out = Path(f"/tmp/probe/runs/noise-{variant.replace(':','_')}-{lv}-{s}")
        shutil.rmtree(out, ignore_errors=True); out.mkdir(parents=True)
        simulate(sc, out)
        e = evaluate(out, sc)
        print(json.dumps({"variant": variant, "db": lv, "seed": s, "ap_cov": round(e["ap_coverage95"], 3),
                          "rel_cov": round(e["rel_coverage95"], 3), "rel_rmse": round(e["rel_rmse_m"], 3),
                          "rel_final": round(e["rel_rmse_final_m"], 3)}), flush=True)
