"""How far the byzantine bench's honest-pair RMSE moves when the paths move by about a millimetre.

    PYTHONPATH=. .venv/bin/python docs/results/session32/sensitivity/byzantine.py OUT SEED [SEED ...]

Each (row, seed) of ``swarm bench byzantine`` is run in lockstep (in-process, a child process, two at a
time) plain and with ``robots.max_speed`` scaled by ``bench_load.PATH_PERTURBATIONS`` (every random draw
unchanged); prints the honest-pair RMSE of each and each row's ratios to the clean runs.
"""

import json
import statistics
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from swarm.evaluation import evaluate
from swarm.experiments.bench_byzantine import LIAR, LIES
from swarm.experiments.bench_load import PATH_PERTURBATIONS
from swarm.experiments.bench_runs import SCENARIOS, _child
from swarm.scenario import load_scenario

ROWS = ["clean", "r4 withholds channel", "d0 +20 dB", "AP +3 m"]
SPEED = load_scenario(SCENARIOS / "byzantine.yaml").robots.max_speed
out, seeds = Path(sys.argv[1]), [int(s) for s in sys.argv[2:]]


def one(task: tuple[str, int, float]) -> float:
    row, seed, f = task
    folder = out / f"{row.replace(' ', '_').replace('+', '')}-s{seed}-p{f}"
    if not (folder / "summary.json").exists():
        _child(["swarm.experiments.offline", str(SCENARIOS / "byzantine.yaml"), str(folder), f"seed={seed}",
                f"robots.max_speed={SPEED * f!r}", *LIES[row]])
    sc = load_scenario(folder / "scenario.yaml")
    return float(evaluate(folder, sc, exclude=frozenset({LIAR}))["rel_rmse_m"])


factors = (1.0, *PATH_PERTURBATIONS)
tasks = [(row, seed, f) for seed in seeds for row in ROWS for f in factors]
with ThreadPoolExecutor(2) as pool:
    got = dict(zip(tasks, pool.map(one, tasks), strict=True))
res = {}
for seed in seeds:
    clean = [got[("clean", seed, f)] for f in factors]
    for row in ROWS:
        v = [got[(row, seed, f)] for f in factors]
        res[f"{row} s{seed}"] = v
        mean, base = statistics.mean(v), statistics.mean(clean)
        print(f"seed {seed} {row:<22} plain {v[0]:.3f}  perturbed {min(v):.3f}-{max(v):.3f} (mean {mean:.3f})"
              f"  x clean plain {v[0] / clean[0]:.3f}  mean x clean mean {mean / base:.3f}")
(out / "honest_rmse.json").write_text(json.dumps(res, indent=1))
