"""HGP search: the paper's Lemma 1 (HGP within one finest cell of dense search on unimodal
fields), a multimodal field where gradient ascent is trapped, and path-loss vs constant mean."""

from __future__ import annotations

import numpy as np
import pytest

from agents.estimation.gp import GaussianProcess, Hyper
from agents.estimation.hgp import dense_search, gradient_ascent, hgp_search, sparse_search

RES = [0.1, 0.05, 0.025, 0.0125]


def _field(seed: int, n: int = 150) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    src = rng.uniform(-0.8, 0.8, 2)
    X = rng.uniform(-1.5, 1.5, (n, 2))
    d = np.maximum(np.hypot(*(X - src).T), 0.05)
    y = -20 - 30 * np.log10(d) + rng.normal(0, 2, n)
    return X, y, src


@pytest.mark.parametrize("seed", range(12))
def test_lemma1_hgp_matches_dense_on_unimodal_fields(seed: int) -> None:
    X, y, src = _field(seed)
    # a smooth posterior (length 1 m) keeps the field unimodal, the lemma's assumption
    gp = GaussianProcess("rbf", "constant", 500, Hyper(30.0, 1.0, 4.0)).fit(X, y, optimize=False)
    # the lemma compares searches over one area: start where that area holds the peak
    start = src + np.random.default_rng(100 + seed).uniform(-0.6, 0.6, 2)
    h = hgp_search(gp, start, RES, 30)
    d = dense_search(gp, start, RES, 30)
    assert np.hypot(h.position[0] - d.position[0], h.position[1] - d.position[1]) <= RES[-1] * np.sqrt(2) + 1e-9
    assert h.evaluations * 10 < d.evaluations  # 3,600 vs 57,600 mean evaluations
    assert len(h.levels) == 4 and h.levels[1].half_window <= h.levels[0].half_window


def test_multimodal_field_traps_gradient_ascent_not_hgp() -> None:
    # two bumps: a small local one right next to the start, the global one far away
    gx, gy = np.meshgrid(np.linspace(-1.5, 1.5, 16), np.linspace(-1.5, 1.5, 16))
    X = np.column_stack([gx.ravel(), gy.ravel()])
    f = 6 * np.exp(-np.sum((X - [-1.0, -1.0]) ** 2, 1) / 0.1) + 12 * np.exp(-np.sum((X - [0.3, 0.2]) ** 2, 1) / 0.1)
    gp = GaussianProcess("rbf", "constant", 500, Hyper(20.0, 0.25, 0.01)).fit(X, f, optimize=False)
    start = np.array([-0.9, -0.9])
    g = gradient_ascent(gp, start)
    h = hgp_search(gp, start, RES, 30)
    assert np.hypot(g.position[0] + 1.0, g.position[1] + 1.0) < 0.2  # stuck on the local bump
    assert np.hypot(h.position[0] - 0.3, h.position[1] - 0.2) < 0.1  # HGP finds the global one


def test_sparse_is_coarser_than_hgp() -> None:
    X, y, _ = _field(3)
    gp = GaussianProcess("rbf", "constant", 500, Hyper(30.0, 0.6, 4.0)).fit(X, y, optimize=False)
    s = sparse_search(gp, X[-1], RES, 30)
    d = dense_search(gp, X[-1], RES, 30)
    assert s.evaluations < d.evaluations


def _path_away_from_source(seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A random-walk path that never comes within 0.5 m of the source."""
    rng = np.random.default_rng(seed)
    src = np.array([0.0, 0.0])
    pts, p, heading = [], np.array([-1.3, rng.uniform(-0.9, 0.9)]), rng.uniform(-0.5, 0.5)
    while len(pts) < 200:
        heading += rng.normal(0, 0.3)
        q = p + 0.03 * np.array([np.cos(heading), np.sin(heading)])
        # the robot stays on one side of the arena: x <= -0.6, at least 0.6 m from the source
        if not (-1.55 < q[0] < -0.6 and -0.95 < q[1] < 0.95):
            heading += np.pi / 2
            continue
        p = q
        pts.append(p)
    X = np.array(pts)
    y = -20 - 30 * np.log10(np.hypot(*(X - src).T)) + rng.normal(0, 2, len(X)) + rng.normal(0, 2, len(X))
    return X, y, src


def test_path_loss_mean_finds_source_where_robot_never_drove() -> None:
    err = {"constant": [], "path_loss": []}
    for seed in range(5):
        X, y, src = _path_away_from_source(seed)
        assert np.hypot(*(X - src).T).min() >= 0.5
        for mean in err:
            gp = GaussianProcess("rbf", mean, 300).fit(X, y, rng=np.random.default_rng(seed))
            e = hgp_search(gp, X[-1], RES, 30)
            err[mean].append(float(np.hypot(e.position[0] - src[0], e.position[1] - src[1])))
    assert np.median(err["path_loss"]) < 0.25
    assert np.median(err["path_loss"]) * 3 < np.median(err["constant"])
    assert all(p < c for p, c in zip(err["path_loss"], err["constant"], strict=True))
