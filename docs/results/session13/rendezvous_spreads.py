"""Initial and final largest pairwise distance of each rendezvous run (RESULTS section 0, session 13).

    python docs/results/session13/rendezvous_spreads.py ROOT > docs/results/session13/rendezvous.json

``ROOT`` holds ``corner-S`` (``scenarios/rendezvous.yaml``) and ``close-S``
(``scenarios/rendezvous_close.yaml``) run folders of ``python -m swarm.experiments.offline
SCENARIO ROOT/KIND-S seed=S``; the spreads come from each folder's ``truth.csv``.
"""

import csv
import itertools
import json
import math
import sys
from pathlib import Path


def spreads(run: Path) -> tuple[float, float]:
    by_tick: dict[int, list[tuple[float, float]]] = {}
    with (run / "truth.csv").open() as f:
        for r in csv.DictReader(f):
            by_tick.setdefault(int(r["tick"]), []).append((float(r["x"]), float(r["y"])))

    def spread(t: int) -> float:
        return max(math.dist(a, b) for a, b in itertools.combinations(by_tick[t], 2))

    return spread(min(by_tick)), spread(max(by_tick))


root = Path(sys.argv[1])
out: dict[str, list[dict[str, float]]] = {}
for kind in ("corner", "close"):
    for run in sorted(root.glob(f"{kind}-*"), key=lambda p: int(p.name.split("-")[1])):
        first, last = spreads(run)
        out.setdefault(kind, []).append({"seed": int(run.name.split("-")[1]), "initial_m": round(first, 3),
                                         "final_m": round(last, 3), "ratio": round(last / first, 3)})
out["summary"] = [{"corners_below_0.5_m": sum(r["final_m"] < 0.5 for r in out.get("corner", [])),
                   "close_ratio_at_most_0.35": sum(r["ratio"] <= 0.35 for r in out.get("close", []))}]
print(json.dumps(out, indent=1))
