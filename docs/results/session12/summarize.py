"""Table of offline lockstep runs: one folder per run, named ``<scenario>-<seed>``, each with the
``summary.json`` of ``python -m swarm.experiments.offline``. Writes the per-seed records to
OUT (default: ``results.json`` beside this script) and prints a markdown table.

    python docs/results/session12/summarize.py RUNS_DIR [OUT]
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

KEYS = ("rel_rmse_m", "rel_rmse_final_m", "ap_ale_mean_m", "ap_coverage95", "rel_coverage95")


def _key(p: Path) -> tuple[str, int]:
    name, seed = p.parent.name.rsplit("-", 1)
    return name, int(seed)


def main(root: Path, out: Path) -> None:
    runs: dict[str, list[dict[str, float]]] = defaultdict(list)
    for f in sorted(root.glob("*/summary.json"), key=_key):
        d = json.loads(f.read_text())
        runs[_key(f)[0]].append({"seed": _key(f)[1], **{k: d[k] for k in KEYS}})
    out.write_text(json.dumps(runs, indent=1))
    print("| scenario | seeds | rel. RMSE m | last 10 % m | AP error m | AP 95 % coverage | rel. 95 % coverage "
          "| AP coverage per seed |")
    print("|---|---|---|---|---|---|---|---|")
    for name, rs in sorted(runs.items()):
        m = {k: float(np.mean([r[k] for r in rs])) for k in KEYS}
        per = " ".join(f"{r['ap_coverage95']:.2f}" for r in rs)
        print(f"| {name} | {len(rs)} | {m['rel_rmse_m']:.3f} | {m['rel_rmse_final_m']:.3f} | {m['ap_ale_mean_m']:.3f} "
              f"| {m['ap_coverage95']:.3f} | {m['rel_coverage95']:.3f} | {per} |")


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]) if len(sys.argv) > 2 else Path(__file__).parent / "results.json")
