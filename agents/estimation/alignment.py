"""Cooperative map alignment (beyond the paper): the frame offset between two robots read from
their RSSI maps, multiplied with the Eq. 11 (AP) Gaussian.

Where two robots' paths cover the same places, their maps of every AP are the same field (walls,
furniture, antenna patterns and all) seen from two frames. Each robot bins its samples into
cells of ``CELL_M`` (:func:`cell_map`: per cell its mean position, and per AP the mean RSSI and
the number of readings). For a candidate offset ``t`` of robot j's frame in robot i's
(j's start in i's frame; ``R`` from the compass-derived frame headings), every cell of j that
falls within ``CELL_M`` of a cell of i is a pair, and each AP both heard there adds the log
likelihood ratio of "the same place" against "two random places of the building"::

    llr = log N(d; 0, v) - log N(d; 0, v + 2 V),     d = m_i - m_j,
    v = S2 / n_i + S2 / n_j + S2_PLACE

(``V`` the variance of the cell means over the building, from both maps). Unpaired cells add
nothing, so without overlap the term is flat. Neighbouring cells and APs do not err
independently (the field is correlated over metres, one robot's readings share its antenna), so
the sum is tempered by ``TEMPER``; fewer than ``MIN_PAIRS`` pairs at every offset: no alignment at
all (the AP-only answer is kept, exactly). The product with the Eq. 11 Gaussian is evaluated on a
grid of offsets around the Eq. 11 mean (its 3 sigma, clipped to ``[HALF_MIN, HALF_MAX]``) and
summarised by its mean and covariance. Pure numpy/scipy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from agents.estimation.relative import RelativeFix

Array = NDArray[np.float64]
CELL_M = 0.5  # m: a cell of the map summary, and how near two cells must be to pair
S2 = 16.0  # dB^2: one reading's variance about its cell's field (indoor fading, about 4 dB)
S2_PLACE = 4.0  # dB^2: two paired cells are up to a cell apart: the field differs there too
TEMPER = 10.0  # the log likelihood ratio's sum, divided: correlated cells and APs (held the truth on ble-tracks)
MIN_PAIRS = 10  # paired cells needed at some offset before the maps say anything
GRID = 41  # offsets per axis
HALF_MIN, HALF_MAX = 1.0, 8.0  # m: the grid's half-width (3 sigma of the Eq. 11 estimate, clipped)


@dataclass(frozen=True)
class CellMap:
    """A robot's RSSI map summary in its own frame: ``P`` (K, 2) cell positions, ``M`` (K, A)
    mean RSSI per AP (NaN: not heard there), ``N`` (K, A) readings behind each mean."""

    aps: tuple[str, ...]
    P: Array
    M: Array
    N: Array

    @property
    def cells(self) -> int:
        return len(self.P)


def cell_map(samples: dict[str, tuple[Array, Array, Array]], cell: float = CELL_M) -> CellMap:
    """Bin every AP's samples ``(X (n, 2), y (n,), weight (n,))`` into cells of ``cell`` metres."""
    aps = tuple(sorted(samples))
    keys: dict[tuple[int, int], int] = {}
    pos: list[Array] = []
    wsum: list[float] = []
    rows: list[tuple[int, int, float, float]] = []  # (cell, ap, weighted rssi sum, weight)
    for a, ap in enumerate(aps):
        X, y, w = samples[ap]
        for (x0, x1), v, wt in zip(X, y, w, strict=True):
            k = (math.floor(x0 / cell), math.floor(x1 / cell))
            c = keys.setdefault(k, len(keys))
            if c == len(pos):
                pos.append(np.zeros(2))
                wsum.append(0.0)
            pos[c] += wt * np.array([x0, x1])
            wsum[c] += wt
            rows.append((c, a, wt * v, wt))
    K, A = len(keys), len(aps)
    S, N = np.zeros((K, A)), np.zeros((K, A))
    for c, a, sv, wt in rows:
        S[c, a] += sv
        N[c, a] += wt
    with np.errstate(invalid="ignore", divide="ignore"):
        M = np.where(N > 0, S / N, np.nan)
    P = np.array(pos) / np.array(wsum)[:, None] if K else np.zeros((0, 2))
    return CellMap(aps, P, M, N)


def _common(own: CellMap, peer: CellMap) -> tuple[Array, Array, Array, Array]:
    """Both maps' columns of the APs both heard, in one order."""
    aps = [a for a in own.aps if a in peer.aps]
    io = [own.aps.index(a) for a in aps]
    ip = [peer.aps.index(a) for a in aps]
    return own.M[:, io], own.N[:, io], peer.M[:, ip], peer.N[:, ip]


def log_likelihood_ratio(own: CellMap, peer: CellMap, offsets: Array, R: Array) -> tuple[Array, Array]:
    """``(llr, pairs)`` per candidate offset (G, 2): the tempered log likelihood ratio of the
    maps agreeing there, and how many cells paired."""
    G = len(offsets)
    llr, pairs = np.zeros(G), np.zeros(G, dtype=int)
    if own.cells == 0 or peer.cells == 0:
        return llr, pairs
    Mo, No, Mp, Np = _common(own, peer)
    if Mo.shape[1] == 0:
        return llr, pairs
    both = np.concatenate([Mo[np.isfinite(Mo)], Mp[np.isfinite(Mp)]])
    V = float(np.var(both)) if len(both) > 1 else 0.0
    tree = cKDTree(own.P)
    Q = peer.P @ R.T
    for g, t in enumerate(offsets):
        d, idx = tree.query(Q + t, distance_upper_bound=CELL_M)
        ok = np.isfinite(d)
        if not ok.any():
            continue
        a, b = Mo[idx[ok]], Mp[ok]
        v = S2 / np.maximum(No[idx[ok]], 1e-9) + S2 / np.maximum(Np[ok], 1e-9) + S2_PLACE
        heard = np.isfinite(a) & np.isfinite(b)
        dd, vv = (a - b)[heard], v[heard]
        llr[g] = float(np.sum(-0.5 * dd * dd / vv - 0.5 * np.log(vv)
                              + 0.5 * dd * dd / (vv + 2 * V) + 0.5 * np.log(vv + 2 * V))) / TEMPER
        pairs[g] = int(ok.sum())
    return llr, pairs


@dataclass(frozen=True)
class Alignment:
    """The offset grid around an Eq. 11 mean and the maps' log likelihood ratio on it."""

    offsets: Array  # (G, 2)
    llr: Array  # (G,)
    step: float

    def posterior(self, mean: Array, cov: Array) -> tuple[Array, Array]:
        """Mean and covariance of ``N(t; mean, cov) * exp(llr(t))`` on the grid."""
        d = self.offsets - mean
        logw = -0.5 * np.einsum("ni,ij,nj->n", d, np.linalg.inv(cov), d) + self.llr
        w = np.exp(logw - logw.max())
        w /= w.sum()
        m = w @ self.offsets
        e = self.offsets - m
        c = (w[:, None] * e).T @ e + np.eye(2) * self.step**2 / 12.0  # grid quantization
        return m, 0.5 * (c + c.T)

    def covers(self, mean: Array) -> bool:
        """Whether ``mean`` lies in the grid's central half (else the grid must be redrawn)."""
        lo, hi = self.offsets.min(0), self.offsets.max(0)
        q = (hi - lo) / 4
        return bool(np.all(mean >= lo + q) and np.all(mean <= hi - q))


def aligned_fix(grid: Alignment | None, fix: RelativeFix, shift: Array) -> RelativeFix:
    """``fix`` (an Eq. 11 estimate ``offset + shift``) with its offset's posterior on ``grid``;
    unchanged without a grid (no overlap)."""
    if grid is None:
        return fix
    m, c = grid.posterior(np.array(fix.position) - shift, np.array(fix.cov))
    return RelativeFix((float(m[0] + shift[0]), float(m[1] + shift[1])),
                       ((float(c[0, 0]), float(c[0, 1])), (float(c[1, 0]), float(c[1, 1]))), fix.aps_used)


def alignment(own: CellMap, peer: CellMap, mean: Array, cov: Array, R: Array) -> Alignment | None:
    """The maps' evidence about the offset around the Eq. 11 estimate ``(mean, cov)``; None when
    they never overlap by ``MIN_PAIRS`` cells (the AP-only answer stands)."""
    half = float(np.clip(3.0 * math.sqrt(float(np.linalg.eigvalsh(cov)[-1])), HALF_MIN, HALF_MAX))
    xs = np.linspace(-half, half, GRID)
    gx, gy = np.meshgrid(xs, xs)
    offsets = np.column_stack([gx.ravel(), gy.ravel()]) + mean
    llr, pairs = log_likelihood_ratio(own, peer, offsets, R)
    if pairs.max(initial=0) < MIN_PAIRS:
        return None
    return Alignment(offsets, np.where(pairs >= MIN_PAIRS, llr, 0.0), float(xs[1] - xs[0]))
