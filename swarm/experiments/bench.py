"""``swarm bench``: benchmarks measured side by side in one run (ratios, not absolute claims).

``core``: for M = 100 and 300 samples in the paper's 3.2 m x 2 m arena, median ms of HGP
(4 levels x 30 x 30), dense search (233 x 233 over level 1's window, same Kronecker evaluator),
the same dense grid evaluated pointwise (no Kronecker), scikit-learn ``predict`` on HGP's
4 x 30 x 30 grids, one incremental add, one hyperparameter refit (warm start, as the agent runs it);
then the default estimator's AP posterior update (both residual models at fixed hyperparameters,
the arena prior) with its levels stopping where the window stops shrinking, and with every level.

``ap``, ``relative``, ``scalability``, ``rendezvous`` (``all``): the paper-reproduction experiments
(:mod:`swarm.experiments.bench_ap`, :mod:`swarm.experiments.bench_runs`), each writing
``table.md``, ``results.json`` and PNG plots to ``--out``/<experiment>/ (default ``results/``).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from agents.estimation.ap_posterior import REFINE_MIN_SHRINK, DenseNoise, ap_posterior, arena_prior
from agents.estimation.gp import GaussianProcess, Hyper, fit_hyperparameters
from agents.estimation.hgp import dense_search, hgp_search
from agents.estimation.kernels import kernel
from agents.estimator import AUTO_MODELS, residual_cov
from swarm.errors import InputError
from swarm.scenario import DEFAULT_RESOLUTIONS

RES = list(DEFAULT_RESOLUTIONS)
ARENA_M = np.array([3.2, 2.0])  # the paper's arena, width and height: where the samples lie


def _median_ms(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t) * 1e3)
    return statistics.median(times)


def _samples(m: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    hx, hy = ARENA_M / 2
    X = np.column_stack([rng.uniform(-hx, hx, m), rng.uniform(-hy, hy, m)])
    d = np.maximum(np.hypot(*X.T), 0.05)
    return X, -20 - 30 * np.log10(d) + rng.normal(0, 2, m) + rng.normal(0, 2, m)


def bench_core(repeat: int = 15) -> dict[str, dict[str, float]]:
    out: dict[str, dict[str, float]] = {}
    from sklearn.gaussian_process import GaussianProcessRegressor
    from sklearn.gaussian_process.kernels import RBF, ConstantKernel

    for m in (300, 100):
        X, y = _samples(m + 1, m)
        gp = GaussianProcess("rbf", "path_loss", m + 1).fit(X[:m], y[:m], rng=np.random.default_rng(0))
        center = X[m - 1]
        h = hgp_search(gp, center, RES, 30)
        grids = [(np.linspace(lv.center[0] - lv.half_window, lv.center[0] + lv.half_window, 30),
                  np.linspace(lv.center[1] - lv.half_window, lv.center[1] + lv.half_window, 30)) for lv in h.levels]
        pts = [np.column_stack([a.ravel(), b.ravel()]) for a, b in (np.meshgrid(xs, ys) for xs, ys in grids)]
        resid = gp.y - gp.mean_fn(gp.X)
        sk = GaussianProcessRegressor(ConstantKernel(gp.hyper.signal_var, "fixed") * RBF(gp.hyper.length, "fixed"),
                                      alpha=gp.hyper.noise_var, optimizer=None).fit(gp.X, resid)
        xs_d = np.linspace(center[0] - 1.45, center[0] + 1.45, 233)
        ys_d = np.linspace(center[1] - 1.45, center[1] + 1.45, 233)
        gx, gy = np.meshgrid(xs_d, ys_d)
        P_dense = np.column_stack([gx.ravel(), gy.ravel()])

        def dense_pointwise() -> None:
            mu = kernel("rbf", P_dense, gp.X, gp.hyper.signal_var, gp.hyper.length) @ gp._alpha
            np.argmax(mu + gp.mean_fn(P_dense))

        def add_one() -> None:
            g2 = GaussianProcess.__new__(GaussianProcess)
            g2.__dict__.update(gp.__dict__)
            g2.add(X[m], y[m])

        row = {
            "hgp_ms": _median_ms(lambda: hgp_search(gp, center, RES, 30), repeat * 4),
            "dense_ms": _median_ms(lambda: dense_search(gp, center, RES, 30), repeat),
            "dense_pointwise_ms": _median_ms(dense_pointwise, max(3, repeat // 3)),
            "sklearn_ms": _median_ms(lambda: [sk.predict(p) for p in pts], repeat),
            "add_ms": _median_ms(add_one, repeat * 4),
            "fit_ms": _median_ms(lambda: fit_hyperparameters("rbf", gp.X, resid, gp.hyper,
                                                             np.random.default_rng(0), 0, 120), max(3, repeat // 3)),
        }
        row |= _posterior_update_ms(X[:m], y[:m], repeat)
        row["dense_over_hgp"] = row["dense_ms"] / row["hgp_ms"]
        row["dense_pointwise_over_hgp"] = row["dense_pointwise_ms"] / row["hgp_ms"]
        row["sklearn_over_hgp"] = row["sklearn_ms"] / row["hgp_ms"]
        out[f"M{m}"] = row
    return out


def _posterior_update_ms(X: np.ndarray, y: np.ndarray, repeat: int) -> dict[str, float]:
    """Median ms of one AP posterior update of the default estimator (every residual model at
    its default hyperparameters, the paper arena's prior), early-stopping levels against all."""
    box = arena_prior(ARENA_M, 0.0, X)
    w = np.ones(len(y))
    Ks = [residual_cov(m, X, w, Hyper()) for m in AUTO_MODELS]

    def update(min_shrink: float) -> None:
        for K in Ks:
            ap_posterior(X, y, DenseNoise(K), box, min_shrink=min_shrink)

    row = {"posterior_ms": _median_ms(lambda: update(REFINE_MIN_SHRINK), repeat),
           "posterior_all_levels_ms": _median_ms(lambda: update(np.inf), repeat)}
    return row | {"all_levels_over_posterior": row["posterior_all_levels_ms"] / row["posterior_ms"]}


def format_core(res: dict[str, dict[str, float]]) -> str:
    cols = ["hgp_ms", "dense_ms", "dense_pointwise_ms", "sklearn_ms", "add_ms", "fit_ms",
            "posterior_ms", "posterior_all_levels_ms",
            "dense_over_hgp", "dense_pointwise_over_hgp", "sklearn_over_hgp", "all_levels_over_posterior"]
    lines = ["| M | " + " | ".join(cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for m, row in res.items():
        lines.append(f"| {m[1:]} | " + " | ".join(f"{row[c]:.3f}" for c in cols) + " |")
    return "\n".join(lines)


DEFAULT_TRIALS = {"ap": 10, "relative": 10, "calibration": 10, "scalability": 5, "rendezvous": 5, "load": 1, "ros2": 3,
                  "byzantine": 10}


def _header(exp: str, seeds: list[int], extra: str = "") -> str:
    import platform

    return (f"`swarm bench {exp} --trials {len(seeds)}` on {platform.node() or 'this machine'} "
            f"({os.cpu_count()} cores, Python {platform.python_version()}); seeds {seeds[0]}..{seeds[-1]}. "
            f"Errors are Euclidean (the paper's code reports per-coordinate RMS = Euclidean / sqrt 2).{extra}")


DEFAULT_SCENARIOS = {"accuracy": "paper_3robots,realistic,three_aps", "real": "ble-tracks,hgprl-lab"}
DEFAULT_VARIANTS = {"real": "ours,ours_no_alignment,paper,paper_wide,path_loss", "scalability": "explore"}


def run_experiment(exp: str, trials: int | None, out: Path, ticks: int | None = None,
                   scenarios: str | None = None, variants: str | None = None) -> None:
    from swarm.experiments import bench_report as rep
    from swarm.experiments import bench_runs

    asked = [n.strip() for n in scenarios.split(",") if n.strip()] if scenarios else None
    scenarios = scenarios or DEFAULT_SCENARIOS.get(exp, "paper_3robots")
    variants = variants or DEFAULT_VARIANTS.get(exp, "ours,paper,path_loss")
    if exp == "real":
        from swarm.experiments import bench_real

        names = [n.strip() for n in scenarios.split(",") if n.strip()]
        chosen = [v.strip() for v in variants.split(",") if v.strip()]
        bench_real.report(bench_real.run(out / "real", names, chosen), out / "real", (
            "`swarm bench real` (real recordings, SPEC section 6): each (dataset, variant) is one "
            "`swarm replay --json` of every robot at once, the channel shared as in a live run. Errors "
            "are Euclidean."))
        return
    seeds = list(range(1, (trials or DEFAULT_TRIALS[exp]) + 1))
    folder = out / exp
    if exp == "ap":
        from swarm.experiments.bench_ap import run as run_ap
        from swarm.scenario import load_scenario

        sc = load_scenario(bench_runs.SCENARIOS / "paper_3robots.yaml")
        res = run_ap(sc, seeds)
        rep.report_ap(res, folder, _header(exp, seeds, " One record per (seed, robot): 3 robots x 300 ticks of "
                                            "random walk each; times measured side by side in one process."))
    elif exp in ("relative", "calibration", "accuracy"):
        names = ([f"paper_noise_{n}db" for n in bench_runs.NOISE_DB] if exp != "accuracy"
                 else [n.strip() for n in scenarios.split(",") if n.strip()])
        for n in names:
            if not (bench_runs.SCENARIOS / f"{n}.yaml").exists():
                raise InputError(f"--scenarios: expected names of scenarios/*.yaml, got {n!r}")
        if ticks is not None and ticks < 2:
            raise InputError(f"--ticks: expected an integer >= 2, got {ticks}")
        # one folder per (scenarios, ticks): two accuracy runs never overwrite each other's table
        sweep = exp in ("relative", "calibration")
        tag = (exp if sweep else f"{exp}-{'+'.join(names)}") + (f"-t{ticks}" if ticks else "")
        wanted = {v.strip() for v in variants.split(",")} | {"ours"}
        known = {label.split()[0] for label in bench_runs.ACCURACY_VARIANTS}
        if wanted - known:
            raise InputError(f"--variants: expected names from {sorted(known)}, got {sorted(wanted - known)}")
        res = bench_runs.accuracy(out / tag, seeds, names, ticks, wanted, draw=exp == "calibration")
        rep.report_accuracy(res, out / tag, _header(exp, seeds, (
            " Each trial is one in-process lockstep run (`swarm.experiments.offline`, the same estimates "
            "as `swarm run`, tested) with `--set seed=S ticks=T agent.gp.mean=M`; the oracle is told the "
            "channel and computes the exact AP posterior from the same `sense.csv`; the channel-prior "
            "oracle is the same posterior with the robots' prior of `rssi_d0` and eta instead."
            + (" Each seed's AP position (uniform in the arena) and path-loss exponent (the robots' "
               "prior) are drawn (`bench_runs.drawn_truth`)." if exp == "calibration" else ""))))
        if sweep:
            rep.plot_vs_noise(res, out / tag)
            rep.plot_coverage_vs_noise(res, out / tag)
    elif exp == "scalability":
        chosen = [v.strip() for v in variants.split(",") if v.strip()]
        if set(chosen) - set(bench_runs.SCALE_VARIANTS):
            raise InputError(f"--variants: expected some of {sorted(bench_runs.SCALE_VARIANTS)}, got {chosen}")
        n_ticks = ticks or bench_runs.SCALE_TICKS
        res = bench_runs.scalability(folder, seeds, chosen, n_ticks)
        rep.report_scalability(res, folder, _header(exp, seeds, (
            f" Each trial is one in-process lockstep run (the same estimates as `swarm run`) of "
            f"`scenarios/scale_*.yaml` with `--set seed=S ticks={n_ticks} agent.behavior=B`; robots start "
            "with no data and learn online. The paper's numbers come from GPs pretrained over each "
            "robot's whole area.")), bench_runs.PAPER_TABLE_III_M)
    elif exp == "load":
        from swarm.experiments import bench_load

        cases = sorted({name for _, name, _ in bench_load.CASES})
        if asked is not None and set(asked) - set(cases):
            raise InputError(f"--scenarios: expected some of {cases}, got {asked}")
        where = folder if asked is None else out / f"load-{'+'.join(asked)}"  # a subset: its own table
        bench_load.report(bench_load.run(where, seeds, asked), where, _header(exp, seeds, (
            " Each trial is one `swarm run ... --set clock=realtime` alone on the machine; per-agent "
            "numbers come from the agents' own stats files (start-up excluded).")))
    elif exp == "ros2":
        from swarm.experiments import bench_ros2

        bench_ros2.report(bench_ros2.run(folder, seeds), folder, _header(exp, seeds, (
            " Each trial is one lockstep `swarm run` of scenarios/scale_6x5_10robots.yaml (10 robots, 300 "
            "ticks) with ros2.enabled off, then on; per-agent numbers from the agents' stats files.")))
    elif exp == "byzantine":
        from swarm.experiments import bench_byzantine

        bench_byzantine.report(bench_byzantine.run(folder, seeds), folder, _header(exp, seeds, (
            " Each trial is one in-process lockstep run of scenarios/byzantine.yaml (5 robots, 300 ticks at "
            "10 Hz), clean and with r4 lying (faults.byzantine).")))
    elif exp == "rendezvous":
        rep.report_rendezvous(bench_runs.rendezvous(folder, seeds), folder,
                              _header(exp, seeds, " Each trial is one `swarm run` of `scenarios/rendezvous.yaml` "
                                      "(600 ticks, corner starts)."), bench_runs.SUCCESS_SPREAD_M)
    else:
        raise AssertionError(exp)


def main(args: argparse.Namespace) -> int:
    if args.trials is not None and args.trials < 1:
        raise InputError(f"--trials: expected an integer >= 1, got {args.trials}")
    if args.experiment == "core":
        from swarm.experiments.bench_parts import bench_parts, format_parts

        res = bench_core()
        parts = bench_parts()
        if args.json:
            print(json.dumps({"search": res, "parts": parts}, indent=1))
        else:
            print(format_core(res))
            print("\nOne agent's CPU per tick by part (ms, median; M = 300 samples, N - 1 peers' gossip):\n")
            print(format_parts(parts))
        return 0
    exps = ["ap", "relative", "scalability", "rendezvous"] if args.experiment == "all" else [args.experiment]
    for exp in exps:
        run_experiment(exp, args.trials, args.out, getattr(args, "ticks", None),
                       getattr(args, "scenarios", None), getattr(args, "variants", None))
    return 0
