"""In-process lockstep runs of one scenario with a discrepancy variant (patch.py), one JSON line
per seed: runs.py VARIANT SCENARIO SEEDS [--drawn] (--drawn: each seed draws its AP and exponent,
bench_runs.drawn_truth, as the calibration bench does)."""
import json
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
import patch

from swarm.evaluation import evaluate
from swarm.experiments.bench_runs import drawn_truth
from swarm.experiments.offline import simulate
from swarm.scenario import load_scenario

variant, scen, seeds = sys.argv[1], Path(sys.argv[2]), [int(s) for s in sys.argv[3].split(",")]
drawn = "--drawn" in sys.argv[4:]
patch.apply(variant)
for s in seeds:
    sets = [f"seed={s}"]
    if drawn:
        sets += drawn_truth(load_scenario(scen, sets), s)
    sc = load_scenario(scen, sets)
    out = Path(f"/tmp/probe/runs/{variant.replace(':', '_')}-{scen.stem}-{s}")
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    simulate(sc, out)
    e = evaluate(out, sc)
    keys = {"ap_cov": "ap_coverage95", "rel_cov": "rel_coverage95", "rel_rmse": "rel_rmse_m",
            "rel_final": "rel_rmse_final_m", "ap_ale": "ap_ale_mean_m"}
    rec = {"variant": variant, "scen": scen.stem, "seed": s} | {k: round(e[v], 3) for k, v in keys.items()}
    print(json.dumps(rec), flush=True)
