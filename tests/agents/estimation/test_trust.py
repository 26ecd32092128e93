"""Robust fusion's checks (agents/estimation/trust.py): liars stand out, honest sources do not."""

from __future__ import annotations

import numpy as np

from agents.estimation.alignment import CellMap, cell_map
from agents.estimation.ap_posterior import Q95, Gaussian2, arena_prior
from agents.estimation.trust import (
    claim_chi2,
    claim_outliers,
    level_contradicts,
    map_level,
    map_misfit,
    map_posterior,
    misfit_outliers,
)


def _map(ap: np.ndarray, rng: np.random.Generator, n: int = 60) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    P = rng.uniform(-2.0, 2.0, (n, 2))
    d = np.maximum(np.linalg.norm(P - ap, axis=1), 0.1)
    return P, -20.0 - 30.0 * np.log10(d) + rng.normal(0, 2.0, n), np.full(n, 3.0)


def test_an_ap_claim_3_m_from_the_peers_own_map_stands_out() -> None:
    rng = np.random.default_rng(7)
    ap = np.array([0.0, 0.0])
    misfits = {}
    for k in range(5):
        P, m, n = _map(ap, rng)
        claim = ap + (np.array([3.0, 0.0]) if k == 4 else rng.normal(0, 0.2, 2))
        misfits[f"r{k}"] = map_misfit(P, m, n, claim, 3.0)
    assert all(v is not None for v in misfits.values())
    assert list(misfit_outliers(misfits)) == ["r4"]  # type: ignore[arg-type]


def test_maps_too_thin_or_too_few_robots_are_not_judged() -> None:
    rng = np.random.default_rng(1)
    P, m, n = _map(np.zeros(2), rng, n=4)
    assert map_misfit(P, m, n, np.zeros(2), 3.0) is None  # 12 readings < MIN_MAP_READINGS
    assert misfit_outliers({"r0": 2.0, "r1": 20.0}) == {}  # two robots: no majority to judge by


def test_a_d0_20_db_off_its_own_map_contradicts_it_and_honest_ones_never_do() -> None:
    rng = np.random.default_rng(11)
    ap = np.array([0.5, -0.3])
    for _ in range(200):
        P, m, n = _map(ap, rng)
        claim = ap + rng.normal(0, 0.2, 2)  # the peer's own AP estimate, roughly right
        level = map_level(P, m, n, claim, 3.0)
        assert level is not None and abs(level - -20.0) < 5.0  # the law's d0, from the map alone
        honest_d0 = -20.0 + rng.normal(0, 1.0)  # its own posterior's d0, about as good
        assert not level_contradicts(level, honest_d0, 1.0)
        assert level_contradicts(level, honest_d0 + 20.0, 1.0)
    assert map_level(*_map(ap, rng, n=4), ap, 3.0) is None  # too few readings: not judged


def _walk_map(ap: np.ndarray | None, rng: np.random.Generator, steps: int = 250) -> tuple[np.ndarray, CellMap]:
    """A short random walk's cell map (0.5 m cells: a handful) of readings from the law with
    2 + 2 dB of noise, and the AP (``None``: somewhere within 0.3 m or so of the path)."""
    X = np.cumsum(rng.normal(0, 0.03, (steps, 2)), axis=0)
    if ap is None:
        ap = X[rng.integers(steps)] + rng.normal(0, 0.3, 2)
    d = np.maximum(np.linalg.norm(X - ap, axis=1), 0.1)
    y = -20.0 - 30.0 * np.log10(d) + rng.normal(0, 2.0 * np.sqrt(2.0), steps)
    return ap, cell_map({"ap0": (X, y, np.ones(steps))})


def test_the_posterior_of_a_few_cells_near_the_ap_holds_the_ap() -> None:
    # near the AP the law is steep across a cell: read as a reading at its cell's mean position,
    # a cell mean claims more certainty than it has (this test: 93 % inside the 95 % ellipse)
    rng = np.random.default_rng(5)
    inside = []
    for _ in range(200):
        ap, cm = _walk_map(None, rng)
        box = arena_prior(np.array([4.0, 3.0]), 0.0, np.vstack([np.zeros((1, 2)), cm.P]))
        post = map_posterior(cm.P, cm.M[:, 0], cm.N[:, 0], box)
        assert post is not None
        inside.append(claim_chi2(post, ap) <= Q95)
    assert np.mean(inside) >= 0.95


def test_a_claim_3_m_from_its_own_maps_posterior_stands_out() -> None:
    rng = np.random.default_rng(2)
    ap = np.array([0.3, -0.2])
    chi2 = {}
    for k in range(5):
        _, cm = _walk_map(ap, rng, steps=400)
        box = arena_prior(np.array([4.0, 3.0]), 0.0, np.vstack([np.zeros((1, 2)), cm.P]))
        post = map_posterior(cm.P, cm.M[:, 0], cm.N[:, 0], box)
        assert post is not None
        chi2[f"r{k}"] = claim_chi2(post, ap + (np.array([3.0, 0.0]) if k == 4 else post.mean - ap))
    assert list(claim_outliers(chi2)) == ["r4"]
    assert map_posterior(cm.P[:1], cm.M[:1, 0], np.array([3.0]), box) is None  # too few readings


def test_a_claim_that_says_it_does_not_know_agrees_with_any_map() -> None:
    """The claim's own covariance counts: at 50 robots every claim of a 30 s run is box-wide
    (std 4 m), and honest robots whose maps had passed near the AP sat 5-58 chi-square from a sharp
    posterior of their own map when only the map's covariance counted."""
    post = Gaussian2(np.array([-2.5, 0.7]), np.diag([0.09, 0.09]))
    claim = np.array([0.0, 0.0])
    assert claim_chi2(post, claim) > 70.0  # the map's covariance alone
    assert claim_chi2(post, claim, ((16.0, 0.0), (0.0, 16.0))) < 0.5  # with the claim's own
    # a confident liar stays far: 3 m off with a 0.5 m std
    assert claim_chi2(post, post.mean + np.array([3.0, 0.0]), ((0.25, 0.0), (0.0, 0.25))) > 20.0
    # the covariances add as matrices (off-diagonal terms included)
    S = np.array([[0.5, 0.2], [0.2, 0.4]])
    d = claim - post.mean
    np.testing.assert_allclose(claim_chi2(post, claim, S), d @ np.linalg.solve(post.cov + S, d))
