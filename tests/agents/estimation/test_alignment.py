"""Cooperative map alignment: flat without overlap, finds a known offset from a shared field."""

from __future__ import annotations

import numpy as np
import pytest

from agents.estimation.alignment import (
    CELL_M,
    S2,
    S2_PLACE,
    TEMPER,
    CellMap,
    alignment,
    cell_map,
    log_likelihood_ratio,
)

APS = ("a", "b", "c", "d")


def _field(P: np.ndarray, rng_seed: int = 0) -> np.ndarray:
    """A smooth building-like field per AP (sums of sinusoids, +/- 8 dB), shape (n, 4)."""
    rng = np.random.default_rng(rng_seed)
    k = rng.normal(0, 1.2, (len(APS), 3, 2))
    ph = rng.uniform(0, 2 * np.pi, (len(APS), 3))
    return -60 + 8 * np.sin(np.einsum("ajd,nd->naj", k, P) + ph).mean(-1)


def _samples(P: np.ndarray, noise: float, seed: int) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    F = _field(P)
    return {ap: (P - P[0], F[:, a] + rng.normal(0, noise, len(P)), np.ones(len(P))) for a, ap in enumerate(APS)}


def _path(start: tuple[float, float], seed: int, n: int = 300) -> np.ndarray:
    rng = np.random.default_rng(seed)
    steps = rng.normal(0, 0.15, (n, 2))
    return np.array(start) + np.clip(np.cumsum(steps, 0), -2.5, 2.5)


def test_cell_map_bins_by_cell_with_weights() -> None:
    X = np.array([[0.1, 0.1], [0.2, 0.3], [0.7, 0.1]])
    cm = cell_map({"a": (X, np.array([-50.0, -54.0, -60.0]), np.array([1.0, 3.0, 1.0])),
                   "b": (X[:1], np.array([-70.0]), np.array([1.0]))})
    assert cm.cells == 2 and cm.aps == ("a", "b")
    assert cm.M[0, 0] == pytest.approx(-53.0) and cm.N[0, 0] == 4.0
    assert cm.M[0, 1] == -70.0 and np.isnan(cm.M[1, 1])


def test_no_overlap_is_flat_and_keeps_the_ap_answer() -> None:
    own = cell_map(_samples(_path((0.0, 0.0), 1), 1.0, 1))
    far = cell_map(_samples(_path((30.0, 0.0), 2), 1.0, 2))
    # Eq. 11 puts far's start about 30 m away, where its path never meets own's: flat
    mean, cov = np.array([30.0, 0.5]), np.eye(2) * 0.5
    assert alignment(own, far, mean, cov, np.eye(2)) is None
    llr, pairs = log_likelihood_ratio(own, far, np.array([30.0]), np.array([0.5]), np.eye(2))
    assert llr.shape == (1, 1) and llr[0, 0] == 0.0 and pairs[0, 0] == 0


def test_a_shared_field_gives_the_frame_offset() -> None:
    P_i = _path((0.0, 0.0), 3)
    P_j = _path((0.8, -0.6), 4)  # overlaps robot i's area
    own, peer = cell_map(_samples(P_i, 2.0, 5)), cell_map(_samples(P_j, 2.0, 6))
    truth = P_j[0] - P_i[0]  # j's start in i's frame (same headings)
    prior_mean, prior_cov = truth + np.array([1.2, -0.9]), np.eye(2) * 1.5**2  # AP-only: 1.5 m off
    grid = alignment(own, peer, prior_mean, prior_cov, np.eye(2))
    assert grid is not None
    m, c = grid.posterior(prior_mean, prior_cov)
    err = m - truth
    assert np.linalg.norm(err) < 0.5 * np.linalg.norm(prior_mean - truth)
    assert err @ np.linalg.solve(c, err) < 5.99  # the 95 % ellipse holds the truth
    assert np.linalg.eigvalsh(c)[-1] < np.linalg.eigvalsh(prior_cov)[-1]
    assert CELL_M == 0.5


def _llr_by_loops(own: CellMap, peer: CellMap, t: np.ndarray, R: np.ndarray) -> tuple[float, int]:
    """The module's formula, one offset, one cell and one AP at a time (the oracle)."""
    where = {tuple(np.floor(p / CELL_M).astype(int)): i for i, p in enumerate(own.P)}
    both = [v for cm in (own, peer) for a in range(len(cm.aps)) if cm.aps[a] in own.aps and cm.aps[a] in peer.aps
            for v in cm.M[:, a] if np.isfinite(v)]
    V, total, pairs = float(np.var(both)), 0.0, 0
    for j, q in enumerate(peer.P):
        i = where.get(tuple(np.floor((R @ q + t) / CELL_M).astype(int)))
        if i is None:
            continue
        pairs += 1
        for ap in set(own.aps) & set(peer.aps):
            a, b = own.M[i, own.aps.index(ap)], peer.M[j, peer.aps.index(ap)]
            if np.isfinite(a) and np.isfinite(b):
                v = S2 / own.N[i, own.aps.index(ap)] + S2 / peer.N[j, peer.aps.index(ap)] + S2_PLACE
                total += (-0.5 * (a - b) ** 2 / v - 0.5 * np.log(v)
                          + 0.5 * (a - b) ** 2 / (v + 2 * V) + 0.5 * np.log(v + 2 * V))
    return total / TEMPER, pairs


def test_grid_lookup_equals_the_formula_cell_by_cell() -> None:
    own = cell_map(_samples(_path((0.0, 0.0), 7), 2.0, 8))
    s = _samples(_path((0.5, 0.3), 9), 2.0, 10)
    s.pop("b")  # the peer heard one AP fewer: only common APs count
    peer = cell_map(s)
    th = 0.4
    R = np.array([[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]])
    xs, ys = np.linspace(-1.5, 2.0, 6), np.linspace(-1.0, 1.0, 5)
    llr, pairs = log_likelihood_ratio(own, peer, xs, ys, R)
    assert llr.shape == pairs.shape == (5, 6)
    for b, y in enumerate(ys):
        for a, x in enumerate(xs):
            want, n = _llr_by_loops(own, peer, np.array([x, y]), R)
            assert pairs[b, a] == n and llr[b, a] == pytest.approx(want, rel=1e-9, abs=1e-9)
    assert pairs.max() > 0 and np.ptp(llr) > 0
