"""The byzantine bench's runs for some seeds and lies, with the working tree's code, each beside
session 24's record of the same run (``docs/results/session24/byzantine/results.json``).

    .venv/bin/python docs/results/session25/byzantine-probes/lies.py OUT 3,6 [clean,d0,...]

LIES are the first words of ``bench_byzantine.LIES``' names (default: every lie).
"""

import json
import sys
from pathlib import Path

from swarm.experiments import bench_byzantine as bb

out, seeds = Path(sys.argv[1]), [int(s) for s in sys.argv[2].split(",")]
if len(sys.argv) > 3:
    wanted = sys.argv[3].split(",")
    bb.LIES = {k: v for k, v in bb.LIES.items() if k.split()[0] in wanted}
res = bb.run(out, seeds)
base = json.loads(Path("docs/results/session24/byzantine/results.json").read_text())
clean = {r["seed"]: r["honest_rmse_m"] for r in base["clean"]}
for lie, recs in res.items():
    for r in recs:
        b = next(x for x in base[lie] if x["seed"] == r["seed"])
        print(f"{lie:<22} s{r['seed']:<3} now {r['honest_rmse_m']:.3f} ({r['honest_rmse_m'] / clean[r['seed']]:.3f}x "
              f"session-24 clean)  session 24 {b['honest_rmse_m']:.3f}  named {r['suspect_peers']} "
              f"(session 24 {b['suspect_peers']})", flush=True)
