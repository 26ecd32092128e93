"""Experiments 2-4 through the real multi-process runtime: every trial is one ``swarm run``.

2. accuracy against the information limit (:func:`accuracy`; ``relative`` is its shadowing-noise
   sweep, paper Fig. 8): ours, the paper's method and the previous default beside the oracle, in
   in-process trials two at a time;
3. scalability (paper Table III online): the four arena/team sizes with robots that ``explore``,
   900 ticks, last-10 % relative RMSE per coordinate beside the paper's pretrained numbers;
4. rendezvous: success rate and final spread.

Each trial runs with ``--set seed=S --set agent.gp.mean=M`` into ``<out>/runs/<tag>``, and the
numbers come from the run folder only (``summary.json``, ``truth.csv``, ``sense.csv``).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agents.estimation.ap_posterior import ETA_PRIOR
from swarm.errors import ProcessFailure
from swarm.lifeline import parented_env
from swarm.scenario import Scenario, load_scenario

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"
RENDEZVOUS_MEANS = ("constant", "bayes")  # the paper's, and ours (the default)
NOISE_DB = (1, 2, 4, 6, 8)
DRAW_SEED = 8  # drawn_truth's stream, apart from the scenario's own seeds
DRAW_ETA_RANGE = (2.0, 4.0)  # indoor exponents; the prior's 3 +/- 0.3 almost never leaves it
SCALE = ("scale_3x2_3robots", "scale_4x3_6robots", "scale_5x4_8robots", "scale_6x5_10robots")
SUCCESS_SPREAD_M = 0.5  # rendezvous succeeds when every pair ends within this distance
CLOSE_SEEDS = 10  # random close starts (scenarios/rendezvous_close.yaml)
CLOSE_RATIO = 0.35  # from close starts: success when the final spread is at most this of the initial


def run_trial(scenario: Path, out: Path, sets: list[str]) -> dict[str, Any]:
    """One ``swarm run`` in a child process; returns its ``summary.json``. Reuses a finished folder."""
    done, ok = out / "summary.json", out / "bench.ok"
    if ok.exists():  # finished by an earlier, interrupted bench: reuse it
        return json.loads(done.read_text())
    if out.exists():
        import shutil

        shutil.rmtree(out)  # an interrupted earlier attempt
    args = [sys.executable, "-m", "swarm.cli", "run", str(scenario), "--out", str(out), "--quiet"]
    for s in sets:
        args += ["--set", s]
    res = subprocess.run(args, capture_output=True, text=True, check=False, env=parented_env())
    if res.returncode != 0:
        raise ProcessFailure(f"swarm run {scenario.name} {' '.join(sets)}", f"exit {res.returncode}",
                             (res.stderr or res.stdout)[-2000:])
    ok.write_text("exit 0\n")
    return json.loads(done.read_text())


# ------------------------------------------------------------------ accuracy against the limit
# the new model, the paper's method, the previous default; the oracle is computed on the first
# variant's run folder (random-walk paths do not depend on the estimates: same samples for all)
ACCURACY_VARIANTS = {
    "ours (bayes)": ["agent.gp.mean=bayes"],
    # the paper's method is its RBF kernel (Eq. 1) too, whatever the scenario's agents use
    "paper (constant)": ["agent.gp.mean=constant", "agent.gp.kernel=rbf"],
    "path_loss": ["agent.gp.mean=path_loss"],
    # behaviours, with our estimator (``ours`` is the scenario's own behaviour: random walk in most)
    "random_walk": ["agent.gp.mean=bayes", "agent.behavior=random_walk"],
    "source_seek": ["agent.gp.mean=bayes", "agent.behavior=source_seek"],
    "explore": ["agent.gp.mean=bayes", "agent.behavior=explore"],
}
ORACLE_EVALS = 300  # oracle posteriors per robot and AP (every tick up to 300 ticks)


def _child(args: list[str]) -> None:
    res = subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, check=False, env=parented_env())
    if res.returncode != 0:
        raise ProcessFailure(" ".join(args[:3]), f"exit {res.returncode}", (res.stderr or res.stdout)[-2000:])


def offline_trial(scenario: Path, out: Path, sets: list[str], oracle_every: int | None = None) -> dict[str, Any]:
    """One in-process lockstep run (exactly ``swarm run``'s estimates, tested) in a child process;
    with ``oracle_every`` also the oracle on its samples. Reuses a finished folder."""
    ok = out / "bench.ok"
    if not ok.exists():
        _child(["swarm.experiments.offline", str(scenario), str(out), *sets])
        if oracle_every is not None:
            _child(["swarm.experiments.oracle", str(out), str(oracle_every)])
        ok.write_text("exit 0\n")
    rec = _accuracy_record(json.loads((out / "summary.json").read_text()))
    if (out / "oracle.json").exists():
        o = json.loads((out / "oracle.json").read_text())
        rec |= {"oracle_" + k: v for k, v in o.items()}
    return rec


def offline_trials(out: Path, trials: list[tuple[str, str, list[str], int | None]],
                   jobs: int) -> list[dict[str, Any]]:
    """:func:`offline_trial` of each ``(scenario name, tag, sets, oracle_every)`` into
    ``out/runs/<tag>``, ``jobs`` at a time, in order, with progress on stderr."""
    from concurrent.futures import ThreadPoolExecutor

    t0 = time.monotonic()

    def run(trial: tuple[str, str, list[str], int | None]) -> dict[str, Any]:
        name, tag, sets, every = trial
        rec = offline_trial(SCENARIOS / f"{name}.yaml", out / "runs" / tag, sets, every)
        _progress(tag, t0)
        return rec

    with ThreadPoolExecutor(jobs) as ex:
        return list(ex.map(run, trials))


def _accuracy_record(s: dict[str, Any]) -> dict[str, float]:
    return {"rmse_m": s["rel_rmse_m"], "rmse_final_m": s["rel_rmse_final_m"], "ale_m": s["ap_ale_mean_m"],
            "ap_cov95": s["ap_coverage95"], "rel_cov95": s["rel_coverage95"], "wall_s": s["wall_s"],
            "gossip_b": s.get("gossip_bytes_mean", float("nan"))}


def drawn_truth(sc: Scenario, seed: int) -> list[str]:
    """``--set`` overrides that draw each AP's position and path-loss exponent from the robots'
    own prior (uniform in the arena, :data:`ETA_PRIOR`), by ``seed``: a fixed truth where the
    prior is densest (an AP mid-arena, the prior's exponent) is held by an honest 95 % ellipse
    more often than 95 % of the time, so calibration is judged over truths the prior allows."""
    rng = np.random.default_rng([DRAW_SEED, seed])
    sets = []
    for i in range(len(sc.access_points)):
        x, y = rng.uniform(*sc.arena.x), rng.uniform(*sc.arena.y)
        eta = float(np.clip(rng.normal(*ETA_PRIOR), *DRAW_ETA_RANGE))
        sets += [f"access_points.{i}.position=[{x:.3f}, {y:.3f}]", f"access_points.{i}.path_loss_exponent={eta:.3f}"]
    return sets


def accuracy(out: Path, seeds: list[int], scenarios: list[str], ticks: int | None,
             variants: set[str] | None = None, jobs: int = 2,
             draw: bool = False) -> dict[str, dict[str, list[dict[str, float]]]]:
    """``{scenario: {variant: [record per seed]}}`` plus ``"oracle"`` and ``"oracle, channel
    prior"``, trials two at a time; ``draw``: each seed's AP truths from :func:`drawn_truth`."""
    tasks = []
    for name in scenarios:
        sc = load_scenario(SCENARIOS / f"{name}.yaml")
        n_ticks = ticks or sc.ticks
        every = max(1, math.ceil(n_ticks / ORACLE_EVALS))
        for i, (label, sets) in enumerate(ACCURACY_VARIANTS.items()):
            if variants is not None and label.split()[0] not in variants:
                continue
            for seed in seeds:
                tag = f"{name}-t{n_ticks}-{label.split()[0]}-s{seed}" + ("-drawn" if draw else "")
                args = [f"seed={seed}", f"ticks={n_ticks}", *sets, *(drawn_truth(sc, seed) if draw else [])]
                tasks.append((name, label, tag, args, every if i == 0 else None))
    recs = offline_trials(out, [(name, tag, args, every) for name, _, tag, args, every in tasks], jobs)
    res: dict[str, dict[str, list[dict[str, float]]]] = {}
    for (name, label, *_), rec in zip(tasks, recs, strict=True):
        by = res.setdefault(name, {})
        by.setdefault(label, []).append(rec)
        for key, row in (("oracle_", "oracle"), ("oracle_prior_", "oracle, channel prior")):
            if f"{key}rel_rmse_m" in rec:
                by.setdefault(row, []).append({"rmse_m": rec[f"{key}rel_rmse_m"],
                                               "rmse_final_m": rec[f"{key}rel_rmse_final_m"],
                                               "ale_m": rec[f"{key}ap_ale_mean_m"],
                                               "ap_cov95": rec.get(f"{key}ap_coverage95", math.nan),
                                               "rel_cov95": rec.get(f"{key}rel_coverage95", math.nan)})
    return res


def _truth(run: Path) -> dict[int, dict[str, tuple[float, float]]]:
    out: dict[int, dict[str, tuple[float, float]]] = {}
    with (run / "truth.csv").open() as f:
        for r in csv.DictReader(f):
            out.setdefault(int(r["tick"]), {})[r["robot"]] = (float(r["x"]), float(r["y"]))
    return out


def spread(points: dict[str, tuple[float, float]]) -> float:
    """Largest pairwise distance."""
    return max(math.dist(a, b) for a, b in itertools.combinations(points.values(), 2))


def _agent_cpu_pct(summary: dict[str, Any]) -> float:
    cpu = [v for k, v in summary.get("cpu_s", {}).items() if k.startswith("agent")]
    return 100.0 * float(np.mean(cpu)) / summary["wall_s"] if cpu and summary.get("wall_s") else float("nan")


def _record(summary: dict[str, Any]) -> dict[str, float]:
    return {"rmse_m": summary["rel_rmse_m"], "rmse_final_m": summary["rel_rmse_final_m"],
            "ale_m": summary["ap_ale_mean_m"], "hgp_p50_ms": summary["hgp_ms"]["p50"],
            "cycle_p50_ms": summary["cycle_ms"]["p50"], "cycle_p95_ms": summary["cycle_ms"]["p95"],
            "gossip_b": summary["gossip_bytes_mean"], "agent_cpu_pct": _agent_cpu_pct(summary),
            "deadline_misses": summary["deadline_misses"], "wall_s": summary["wall_s"]}


def _progress(tag: str, t0: float) -> None:
    print(f"  {tag:<40} done at {time.monotonic() - t0:7.1f} s", file=sys.stderr, flush=True)


# Table III online: the paper's four arena / team sizes, robots that choose where to measure
SCALE_TICKS = 900
SCALE_VARIANTS = {"explore": ["agent.behavior=explore"], "random_walk": ["agent.behavior=random_walk"]}
# the paper's Table III, HGP-RL with GPs pretrained over each robot's whole area: relative RMSE per
# coordinate (its code's metric, Euclidean / sqrt 2), m
PAPER_TABLE_III_M = {"scale_3x2_3robots": 0.073, "scale_4x3_6robots": 0.092,
                     "scale_5x4_8robots": 0.103, "scale_6x5_10robots": 0.124}


def scalability(out: Path, seeds: list[int], variants: list[str], ticks: int = SCALE_TICKS,
                jobs: int = 2) -> dict[str, dict[str, list[dict[str, float]]]]:
    """``{size: {variant: [record per seed]}}``: in-process lockstep trials (``swarm run``'s
    estimates, tested), two at a time."""
    tasks = [(name, v, seed) for name in SCALE for v in variants for seed in seeds]
    recs = offline_trials(out, [(name, f"{name}-t{ticks}-{v}-s{seed}",
                                 [f"seed={seed}", f"ticks={ticks}", *SCALE_VARIANTS[v]], None)
                                for name, v, seed in tasks], jobs)
    res: dict[str, dict[str, list[dict[str, float]]]] = {}
    for (name, v, _), rec in zip(tasks, recs, strict=True):
        res.setdefault(name, {}).setdefault(v, []).append(rec)
    return res


def rendezvous(out: Path, seeds: list[int]) -> dict[str, list[dict[str, float]]]:
    res: dict[str, list[dict[str, float]]] = {}
    t0 = time.monotonic()
    for mean in RENDEZVOUS_MEANS:
        for seed in seeds:
            tag = f"rendezvous-{mean}-s{seed}"
            run = out / "runs" / tag
            s = run_trial(SCENARIOS / "rendezvous.yaml", run, [f"seed={seed}", f"agent.gp.mean={mean}"])
            truth = _truth(run)
            first, last = spread(truth[min(truth)]), spread(truth[max(truth)])
            rec = _record(s) | {"spread0_m": first, "spread_m": last, "ratio": last / first,
                                "success": float(last < SUCCESS_SPREAD_M)}
            res.setdefault(mean, []).append(rec)
            _progress(tag, t0)
    for seed in range(1, CLOSE_SEEDS + 1):  # ours from random close starts
        tag = f"rendezvous_close-bayes-s{seed}"
        run = out / "runs" / tag
        s = run_trial(SCENARIOS / "rendezvous_close.yaml", run, [f"seed={seed}"])
        truth = _truth(run)
        first, last = spread(truth[min(truth)]), spread(truth[max(truth)])
        res.setdefault("bayes, close starts", []).append(
            _record(s) | {"spread0_m": first, "spread_m": last, "ratio": last / first,
                          "success": float(last <= CLOSE_RATIO * first)})
        _progress(tag, t0)
    return res
