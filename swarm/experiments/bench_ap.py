"""Experiment 1, AP source prediction (paper Fig. 7, Table I), on the estimation core directly.

Per trial (seed), every robot of the paper scenario random-walks 300 ticks in the simulated
world exactly as its agent would (same controller, same seeded goals), and its own-frame samples
are the training set. For each GP mean (``constant``, the paper's, and ``path_loss``, ours) we fit
once (training time) and run every search (inference time): HGP (4 levels), GPR-Dense (finest
resolution over level 1's window, with our Kronecker evaluator and evaluated point by point as a
generic GP library does), GPR-Sparse (coarsest), gradient ascent from the robot's last position;
and HGP with 1 to 6 levels. Error is the Euclidean distance to the true AP in the
robot's own frame (SPEC section 5).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial

import numpy as np

from agents.behaviors import MotionLimits, WalkState, random_walk
from agents.estimation.gp import GaussianProcess
from agents.estimation.hgp import SourceEstimate, dense_search, gradient_ascent, hgp_search, sparse_search
from agents.estimation.mean import MeanName
from sim_world.core import WorldParams, in_start_frame, initial_state, observe, step
from swarm.scenario import Scenario

LEVEL_RES = (0.1, 0.05, 0.025, 0.0125, 0.00625, 0.003125)  # HGP with L levels uses the first L


@dataclass(frozen=True)
class Path:
    """One robot's training set in its own frame, and the true AP there."""

    X: np.ndarray  # (n, 2)
    y: np.ndarray  # (n,)
    ap: np.ndarray  # (2,)


def random_walk_paths(sc: Scenario) -> list[Path]:
    """Every robot's (position, RSSI of the first AP) along its random walk, in its own frame."""
    p = WorldParams.from_scenario(sc)
    state = initial_state(p)
    lim = MotionLimits(max_speed=sc.robots.max_speed)
    rngs = [np.random.default_rng([sc.seed, 2, i]) for i in range(len(p.robot_ids))]
    walks = [WalkState() for _ in p.robot_ids]
    xs: list[list[np.ndarray]] = [[] for _ in p.robot_ids]
    ys: list[list[float]] = [[] for _ in p.robot_ids]
    for tick in range(sc.ticks):
        obs = observe(state, p)
        cmds = np.zeros((len(p.robot_ids), 2))
        for i in range(len(p.robot_ids)):
            x, y, th = (float(v) for v in obs.odom[i])
            pose = (x, y, th)
            xs[i].append(obs.odom[i, :2].copy())
            ys[i].append(float(obs.rssi[i, 0]))
            walks[i], lin, ang = random_walk(walks[i], pose, rngs[i], lim)
            cmds[i] = (lin, ang)
        if tick < sc.ticks - 1:
            state = step(state, cmds, p)
    ap_world = np.asarray(sc.access_points[0].position, dtype=float)
    return [Path(np.array(xs[i]), np.array(ys[i]), in_start_frame(ap_world[None, :], p.start[i])[0])
            for i in range(len(p.robot_ids))]


def _timed(fn: Callable[[], SourceEstimate]) -> tuple[SourceEstimate, float]:
    t = time.perf_counter()
    est = fn()
    return est, (time.perf_counter() - t) * 1e3


def evaluate_path(path: Path, mean: MeanName, seed: int, res: tuple[float, ...] = LEVEL_RES[:4],
                  grid: int = 30) -> dict[str, dict[str, float]]:
    """Error and times of every method on one path; returns ``{method: {err_m, train_ms, infer_ms}}``."""
    t = time.perf_counter()
    gp = GaussianProcess("rbf", mean, len(path.y)).fit(path.X, path.y, rng=np.random.default_rng(seed))
    train_ms = (time.perf_counter() - t) * 1e3
    robot = path.X[-1]
    src = gp.mean_fn.source
    center = src if src is not None else robot  # as the agent does (agents.estimator)
    half = (grid - 1) * res[0] / 2.0
    axis = np.arange(-half, half + res[-1] / 2, res[-1])
    gx, gy = np.meshgrid(center[0] + axis, center[1] + axis)
    dense_points = np.column_stack([gx.ravel(), gy.ravel()])

    def dense_pointwise() -> SourceEstimate:
        # the same dense grid evaluated point by point, as a generic GP library predicts it
        mu = gp.mean_at(dense_points)
        k = int(np.argmax(mu))
        return SourceEstimate((float(dense_points[k, 0]), float(dense_points[k, 1])), 0.0, float(mu[k]), len(mu))

    methods: dict[str, Callable[[], SourceEstimate]] = {
        "HGP": lambda: hgp_search(gp, center, res, grid),
        "GPR-Dense": lambda: dense_search(gp, center, res, grid),
        "GPR-Dense-pointwise": dense_pointwise,
        "GPR-Sparse": lambda: sparse_search(gp, center, res, grid),
        "Gradient": lambda: gradient_ascent(gp, robot),
    }
    for levels in range(1, len(LEVEL_RES) + 1):
        methods[f"HGP-L{levels}"] = partial(hgp_search, gp, center, LEVEL_RES[:levels], grid)
    out = {}
    for name, fn in methods.items():
        fn()  # warm caches: time the steady state, as an agent runs it every tick
        est, ms = _timed(fn)
        out[name] = {"err_m": float(math.dist(est.position, path.ap)), "train_ms": train_ms, "infer_ms": ms}
    return out


def run(sc: Scenario, seeds: list[int]) -> dict[str, dict[str, list[dict[str, float]]]]:
    """``{mean: {method: [one record per (seed, robot)]}}``."""
    out: dict[str, dict[str, list[dict[str, float]]]] = {}
    for seed in seeds:
        paths = random_walk_paths(sc.model_copy(update={"seed": seed}))
        for mean in ("constant", "path_loss"):
            for k, path in enumerate(paths):
                for method, rec in evaluate_path(path, mean, seed * 100 + k).items():
                    out.setdefault(mean, {}).setdefault(method, []).append(rec)
    return out
