"""The information limit: a Bayesian estimator that is told the channel and sees the same samples.

For every robot and AP it knows ``rssi_d0``, ``eta``, the shadowing field's law (independent 1 cm
cells, or the exponential correlation), the multipath std and the quantization, and computes the
exact posterior mean of the AP from the robot's samples in ``sense.csv`` up to each tick, with the
robot's own prior (``arena_prior``: what an online robot knows of where the AP may be). Eq. 11 on
those means gives the relative estimates; errors use the same truth and ticks as :mod:`swarm.evaluation`.
The same posterior with the channel's prior in place of the channel (``channel="prior"``) is an
honest robot's answer given everything but ``rssi_d0`` and ``eta``: its coverage is the
calibration target on a scenario whose truths sit where the prior is densest.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from agents.estimation.ap_posterior import BASE_PRIOR, CellNoise, DenseNoise, Gaussian2, ap_posterior, arena_prior
from agents.estimation.kernels import sqdist
from agents.estimation.relative import FrameView, inside95, locate_neighbor
from sim_world.radio import CELL
from swarm.evaluation import rmse
from swarm.frames import to_frame
from swarm.heap import keep_large_blocks
from swarm.scenario import Scenario

Array = NDArray[np.float64]
KNOWN = 1e-10  # variance of the "known" channel weights
QUANT_VAR = 1.0 / 12.0  # dB^2: rounding to whole dBm
Channel = Literal["known", "prior"]


@dataclass(frozen=True)
class Samples:
    ticks: NDArray[np.int64]
    odom: Array  # (M, 2) own frame
    world: Array  # (M, 2) true positions (the channel's cells)
    rssi: Array


def _noise(sc: Scenario, s: Samples, n: int) -> CellNoise | DenseNoise:
    r = sc.radio
    iid = r.multipath_std**2 + (QUANT_VAR if r.quantize else 0.0) + 1e-6
    if r.shadowing_correlation > 0:
        d = np.sqrt(sqdist(s.world[:n], s.world[:n]))
        K = r.shadowing_std**2 * np.exp(-d / r.shadowing_correlation) + iid * np.eye(n)
        return DenseNoise(K)
    cells = np.floor(s.world[:n] / CELL).astype(np.int64)
    key = cells[:, 0] * 10_000_019 + cells[:, 1]
    return CellNoise(key, iid, r.shadowing_std**2)


TruthTable = dict[tuple[int, str], tuple[float, float, float]]


def load_samples(run: Path, sc: Scenario) -> tuple[dict[tuple[str, str], Samples], TruthTable]:
    """Every robot's samples per AP in tick order, and ``truth.csv`` by (tick, robot)."""
    truth: TruthTable = {}
    with (run / "truth.csv").open() as f:
        for r in csv.DictReader(f):
            truth[(int(r["tick"]), r["robot"])] = (float(r["x"]), float(r["y"]), float(r["theta"]))
    rows: dict[tuple[str, str], list[tuple[int, float, float, float]]] = {}
    with (run / "sense.csv").open() as f:
        for r in csv.DictReader(f):
            rows.setdefault((r["robot"], r["ap"]), []).append(
                (int(r["tick"]), float(r["odom_x"]), float(r["odom_y"]), float(r["rssi"])))
    out = {}
    for key, rr in rows.items():
        a = np.array(sorted(rr))
        ticks = a[:, 0].astype(np.int64)
        world = np.array([truth[(int(t), key[0])][:2] for t in ticks])
        out[key] = Samples(ticks, a[:, 1:3], world, a[:, 3])
    return out, truth


def oracle_run(run: Path, sc: Scenario, every: int = 1, channel: Channel = "known") -> dict[str, float]:
    """Relative RMSE (all ticks >= warmup, last 10 %), the last evaluated tick's AP error and the
    AP and relative 95 % coverage of the exact posterior, on ticks ``warmup, warmup + every, ...``.
    ``channel="prior"``: not told ``rssi_d0`` and ``eta`` but given the robots' own prior of them
    (:data:`BASE_PRIOR`); the exact posterior of a robot that knows everything else, whose
    coverage is what an honest estimator's is on this scenario."""
    samples, truth = load_samples(run, sc)
    robots = sc.robots.ids
    start = {rid: truth[(0, rid)] for rid in robots}
    aps = {ap.id: ap for ap in sc.access_points}
    ticks_done = 1 + max(t for t, _ in truth)
    warm = sc.metrics.warmup_ticks
    eval_ticks = list(range(warm, ticks_done, every))
    final_from = sc.ticks - max(1, math.ceil(0.1 * sc.ticks))
    fixes: dict[tuple[int, str], dict[str, tuple[Array, Array]]] = {}
    ap_err: list[float] = []
    ap_in: list[bool] = []  # whether each AP posterior's 95 % ellipse holds the AP
    rel_in: list[bool] = []
    for rid in robots:
        arena = np.array([sc.arena.width, sc.arena.height])
        for ap_id, ap in aps.items():
            s = samples.get((rid, ap_id))
            if s is None:
                continue
            beta = (Gaussian2(np.array([ap.rssi_d0, ap.path_loss_exponent]), KNOWN * np.eye(2))
                    if channel == "known" else BASE_PRIOR)
            true_c = np.array(to_frame(start[rid], *ap.position))
            for t in eval_ticks:
                n = int(np.searchsorted(s.ticks, t, side="right"))
                if n < 2:
                    continue
                # the robot's own prior from the path so far (arena_prior), as the agent's
                box = arena_prior(arena, start[rid][2], np.vstack([np.zeros((1, 2)), s.odom[:n]]))
                post = ap_posterior(s.odom[:n], s.rssi[:n], _noise(sc, s, n), box, beta,
                                    grid=sc.agent.hgp.grid, levels=sc.agent.hgp.levels, model_choice=False)
                fixes.setdefault((t, rid), {})[ap_id] = (post.mean, post.cov)
                d = post.mean - true_c
                ap_in.append(inside95(float(d[0]), float(d[1]), *_sym(post.cov)))
                if t == eval_ticks[-1]:
                    ap_err.append(float(np.linalg.norm(d)))
    odom = {(int(t), rid): (float(x), float(y)) for (rid, _), s in samples.items()
            for t, (x, y) in zip(s.ticks, s.odom, strict=True)}
    errs, final = [], []
    for t in eval_ticks:
        for i in robots:
            for j in robots:
                if i == j or (t, i) not in fixes or (t, j) not in fixes or (t, j) not in odom:
                    continue
                me = FrameView({a: (tuple(m), c) for a, (m, c) in fixes[(t, i)].items()}, (0.0, 0.0),
                               start[i][2])
                peer = FrameView({a: (tuple(m), c) for a, (m, c) in fixes[(t, j)].items()}, odom[(t, j)],
                                 start[j][2])
                fix = locate_neighbor(me, peer)
                if fix is None:
                    continue
                tx, ty = to_frame(start[i], *truth[(t, j)][:2])
                dx, dy = fix.position[0] - tx, fix.position[1] - ty
                e = math.hypot(dx, dy)
                errs.append(e)
                rel_in.append(inside95(dx, dy, *_sym(np.array(fix.cov))))
                if t >= final_from:
                    final.append(e)
    return {"rel_rmse_m": rmse(errs), "rel_rmse_final_m": rmse(final),
            "ap_ale_mean_m": float(np.mean(ap_err)) if ap_err else float("nan"),
            "ap_coverage95": float(np.mean(ap_in)) if ap_in else float("nan"),
            "rel_coverage95": float(np.mean(rel_in)) if rel_in else float("nan")}


def _sym(cov: Array) -> tuple[float, float, float]:
    return float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])


def main() -> int:
    """``python -m swarm.experiments.oracle RUN_DIR [EVERY]``: writes ``RUN_DIR/oracle.json``."""
    import json
    import sys

    from threadpoolctl import threadpool_limits

    from swarm.scenario import load_scenario

    keep_large_blocks()
    run = Path(sys.argv[1])
    every = int(sys.argv[2]) if len(sys.argv) > 2 else 1
    with threadpool_limits(1):
        sc = load_scenario(run / "scenario.yaml")
        res = oracle_run(run, sc, every)
        res |= {f"prior_{k}": v for k, v in oracle_run(run, sc, every, "prior").items()}
    (run / "oracle.json").write_text(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    from swarm.lifeline import die_with_parent

    die_with_parent()
    raise SystemExit(main())
