import sys, json, shutil
sys.path.insert(0, str(__import__("pathlib").Path(__file__).parent))
from pathlib import Path
import patch
from swarm.scenario import load_scenario
from swarm.experiments.offline import simulate
from swarm.evaluation import evaluate
variant, seeds, scen, *extra = sys.argv[1], [int(s) for s in sys.argv[2].split(",")], sys.argv[3], *sys.argv[4:]
patch.apply(variant)
for s in seeds:
    out = Path(f"/tmp/probe/runs/{variant.replace(':','_')}-{Path(scen).stem}-{s}")
    shutil.rmtree(out, ignore_errors=True); out.mkdir(parents=True)
    sc = load_scenario(Path(scen), [f"seed={s}", *extra])
    simulate(sc, out)
    e = evaluate(out, sc)
    print(json.dumps({"variant": variant, "scen": Path(scen).stem, "seed": s, "ap_cov": round(e["ap_coverage95"], 3),
                      "rel_cov": round(e["rel_coverage95"], 3), "rel_rmse": round(e["rel_rmse_m"], 3),
                      "rel_final": round(e["rel_rmse_final_m"], 3), "ap_ale": round(e["ap_ale_mean_m"], 3)}), flush=True)
