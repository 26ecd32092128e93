"""``swarm bench byzantine``: one of 5 robots lies with a valid certificate (robust fusion).

``scenarios/byzantine.yaml`` (5 robots, 4 m x 3 m, 30 s at 10 Hz), each seed run clean and with
robot r4 lying (``faults.byzantine``): a channel d0 20 dB off, an AP estimate 3 m off, replayed old
gossip with a fresh seq. Per run: the relative RMSE of the honest pairs (observer and target both
honest: what a lie must not move), its ratio to the clean run of the same seed, and the robots
named in ``suspect_peers``. Each run is one in-process lockstep run in a child process, two at a
time.
"""

from __future__ import annotations

import json
import math
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from swarm.evaluation import evaluate
from swarm.experiments import bench_report as rep
from swarm.experiments.bench_runs import SCENARIOS, _child
from swarm.scenario import load_scenario

LIAR = "r4"
LIES = {
    "clean": [],
    "d0 +20 dB": [f"faults.byzantine.robot={LIAR}", "faults.byzantine.d0_offset_db=20.0"],
    # the same lie, sent from r4's first fit on (an honest robot shares its channel only once its
    # AP posterior is tight: without this, r4 of some seeds never has a summary to lie with)
    "d0 +20 dB eager": [f"faults.byzantine.robot={LIAR}", "faults.byzantine.d0_offset_db=20.0",
                        "faults.byzantine.eager_channel=true"],
    "AP +3 m": [f"faults.byzantine.robot={LIAR}", "faults.byzantine.ap_offset_m=3.0"],
    "replay": [f"faults.byzantine.robot={LIAR}", "faults.byzantine.replay=true"],
    # no lie: r4 keeps its channel summaries to itself. A filter refusing every lie of r4's loses
    # what its honest summaries would have told: this is the best it can reach
    "r4 withholds channel": [f"faults.byzantine.robot={LIAR}", "faults.byzantine.withhold_channel=true"],
}
HONEST = ("clean", "r4 withholds channel")
TARGET_RATIO = 1.1


def _record(run: Path) -> dict[str, object]:
    s = json.loads((run / "summary.json").read_text())
    honest = evaluate(run, load_scenario(run / "scenario.yaml"), exclude=frozenset({LIAR}))
    return {"honest_rmse_m": honest["rel_rmse_m"], "honest_cov95": honest["rel_coverage95"],
            "suspect_peers": s["suspect_peers"], "rel_rmse_m": s["rel_rmse_m"], "rel_cov95": s["rel_coverage95"]}


def run(out: Path, seeds: list[int], jobs: int = 2) -> dict[str, list[dict[str, object]]]:
    tasks = [(lie, seed) for seed in seeds for lie in LIES]
    t0 = time.monotonic()

    def one(task: tuple[str, int]) -> dict[str, object]:
        lie, seed = task
        folder = out / "runs" / f"{lie.replace(' ', '_').replace('+', '')}-s{seed}"
        if not (folder / "bench.ok").exists():
            _child(["swarm.experiments.offline", str(SCENARIOS / "byzantine.yaml"), str(folder), f"seed={seed}",
                    *LIES[lie]])
            (folder / "bench.ok").write_text("exit 0\n")
        print(f"  {lie:<10} seed {seed} done at {time.monotonic() - t0:7.1f} s", flush=True)
        return _record(folder) | {"seed": seed}

    with ThreadPoolExecutor(jobs) as ex:
        recs = list(ex.map(one, tasks))
    res: dict[str, list[dict[str, object]]] = {lie: [] for lie in LIES}
    for (lie, _), rec in zip(tasks, recs, strict=True):
        res[lie].append(rec)
    return res


def _pooled(recs: list[dict[str, object]]) -> float:
    return math.sqrt(sum(_rmse(r) ** 2 for r in recs) / len(recs))


def _rmse(rec: dict[str, object]) -> float:
    v = rec["honest_rmse_m"]
    assert isinstance(v, float)
    return v


def _named(rec: dict[str, object]) -> list[str]:
    v = rec["suspect_peers"]
    assert isinstance(v, list)
    return [str(p) for p in v]


def report(res: dict[str, list[dict[str, object]]], out: Path, header: str) -> None:
    clean = {r["seed"]: _rmse(r) for r in res["clean"]}
    ref = {r["seed"]: _rmse(r) for r in res[HONEST[1]]}
    # r4 shared a channel summary at all only where withholding it changes the honest estimates
    shared = {seed for seed in clean if ref[seed] != clean[seed]}
    rows = []
    for lie, recs in res.items():
        rmse = {r["seed"]: _rmse(r) for r in recs}
        ratios = [rmse[s] / clean[s] for s in rmse]
        honest = lie in HONEST
        named = sum(r["suspect_peers"] == ([] if honest else [LIAR]) for r in recs)
        named_txt = f"{named}/{len(recs)}"
        if lie == "d0 +20 dB":  # a channel lie is sent only by a robot that has a summary to share
            sent = [r for r in recs if r["seed"] in shared]
            named_txt += f" ({sum(r['suspect_peers'] == [LIAR] for r in sent)}/{len(sent)} that sent one)"
        others = sum(any(p != LIAR for p in _named(r)) for r in recs)
        rows.append([lie, f"{_pooled(recs):.3f}", f"{_pooled(recs) / _pooled(res['clean']):.3f}",
                     f"{max(ratios):.3f}", f"{sum(x <= TARGET_RATIO for x in ratios)}/{len(ratios)}",
                     f"{_pooled(recs) / _pooled(res[HONEST[1]]):.3f}",
                     f"{sum(rmse[s] / ref[s] <= TARGET_RATIO for s in rmse)}/{len(rmse)}", named_txt, str(others)])
    text = header + "\n\n" + rep.table(
        ["run", "honest-pair RMSE m (pooled)", "/ clean", "worst seed / clean", f"seeds <= {TARGET_RATIO}x clean",
         "/ r4 withholding", f"seeds <= {TARGET_RATIO}x withholding", "suspect_peers exactly [] / [r4]",
         "runs naming an honest robot"], rows)
    per = [[str(r["seed"]), *(f"{_rmse(x):.3f} {','.join(_named(x)) or '-'}"
                              for x in (next(y for y in res[lie] if y["seed"] == r["seed"]) for lie in res))]
           for r in res["clean"]]
    text += "\n\nPer seed, honest-pair RMSE m and the robots named:\n\n" + rep.table(["seed", *res], per)
    rep.write(out, "byzantine", text, res)
