"""Cooperative map alignment (beyond the paper): the frame offset between two robots read from
their RSSI maps, multiplied with the Eq. 11 (AP) Gaussian.

Where two robots' paths cover the same places, their maps of every AP are the same field (walls,
furniture, antenna patterns and all) seen from two frames. Each robot bins its samples into
cells of ``CELL_M`` (:func:`cell_map`: per cell its mean position, and per AP the mean RSSI and
the number of readings). For a candidate offset ``t`` of robot j's frame in robot i's
(j's start in i's frame; ``R`` from the compass-derived frame headings), every cell of j whose
shifted position falls in a cell of i is a pair, and each AP both heard there adds the log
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
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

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


def _pair_llr(own: CellMap, peer: CellMap) -> Array:
    """``(K_own + 1, K_peer)``: the untempered log likelihood ratio of own cell i and peer cell j
    being the same place, summed over the APs both heard there (the module's formula); the last
    row is zero (a peer cell on no own cell adds nothing). It does not depend on the offset, so
    the offset grid only looks pairs up."""
    Mo, No, Mp, Np = _common(own, peer)
    C = np.zeros((own.cells + 1, peer.cells))
    both = np.concatenate([Mo[np.isfinite(Mo)], Mp[np.isfinite(Mp)]])
    V = float(np.var(both)) if len(both) > 1 else 0.0
    for a in range(Mo.shape[1]):
        io, jp = np.flatnonzero(np.isfinite(Mo[:, a])), np.flatnonzero(np.isfinite(Mp[:, a]))
        d = Mo[io, a][:, None] - Mp[jp, a][None, :]
        v = (S2 / np.maximum(No[io, a], 1e-9))[:, None] + (S2 / np.maximum(Np[jp, a], 1e-9))[None, :] + S2_PLACE
        C[np.ix_(io, jp)] += -0.5 * d * d / v - 0.5 * np.log(v) + 0.5 * d * d / (v + 2 * V) + 0.5 * np.log(v + 2 * V)
    return C


def _bins(v: Array, lo: int, n: int) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
    """Cell index along one axis (``lo`` the first, ``n`` cells) and whether it is inside."""
    k = np.floor(v / CELL_M).astype(np.int64) - lo
    return np.clip(k, 0, n - 1), (k >= 0) & (k < n)


def log_likelihood_ratio(own: CellMap, peer: CellMap, xs: Array, ys: Array, R: Array) -> tuple[Array, Array]:
    """``(llr, pairs)``, each (len(ys), len(xs)), on the grid of offsets ``(xs[a], ys[b])``: the
    tempered log likelihood ratio of the maps agreeing there, and how many cells paired. A peer
    cell pairs with the own cell whose ``CELL_M`` bin its shifted position falls in: a table
    lookup, separable per axis, so the grid costs (Gx + Gy) x K_peer floors and one gather."""
    shape = (len(ys), len(xs))
    if own.cells == 0 or peer.cells == 0 or not set(own.aps) & set(peer.aps):
        return np.zeros(shape), np.zeros(shape, dtype=int)
    C = _pair_llr(own, peer).ravel()
    ob = np.floor(own.P / CELL_M).astype(np.int64)
    lo, n = ob.min(0), ob.max(0) - ob.min(0) + 1
    table = np.full(int(n[0] * n[1]), own.cells, dtype=np.int64)  # own.cells: C's zero row
    table[(ob[:, 0] - lo[0]) * n[1] + ob[:, 1] - lo[1]] = np.arange(own.cells)
    Q = peer.P @ R.T
    kx, inx = _bins(xs[:, None] + Q[None, :, 0], int(lo[0]), int(n[0]))  # (Gx, Kp)
    ky, iny = _bins(ys[:, None] + Q[None, :, 1], int(lo[1]), int(n[1]))  # (Gy, Kp)
    own_idx = np.where(iny[:, None, :] & inx[None, :, :], table[ky[:, None, :] + kx[None, :, :] * n[1]], own.cells)
    llr = C[own_idx * peer.cells + np.arange(peer.cells)].sum(-1) / TEMPER
    return llr, (own_idx < own.cells).sum(-1)


@dataclass(frozen=True)
class Alignment:
    """The offset grid around an Eq. 11 mean and the maps' log likelihood ratio on it."""

    offsets: Array  # (G, 2)
    llr: Array  # (G,)
    step: float

    @cached_property
    def _central(self) -> tuple[float, float, float, float]:
        lo, hi = self.offsets.min(0), self.offsets.max(0)
        q = (hi - lo) / 4
        return float(lo[0] + q[0]), float(lo[1] + q[1]), float(hi[0] - q[0]), float(hi[1] - q[1])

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

    def covers(self, mean: Array | tuple[float, float]) -> bool:
        """Whether ``mean`` lies in the grid's central half (else the grid must be redrawn)."""
        x0, y0, x1, y1 = self._central
        return bool(x0 <= mean[0] <= x1 and y0 <= mean[1] <= y1)


def aligned_fix(grid: Alignment | None, fix: RelativeFix, shift: Array,
                offset: tuple[Array, Array] | None = None) -> RelativeFix:
    """``fix`` (an Eq. 11 estimate ``offset + shift``) with its offset's posterior on ``grid``
    (or the given ``offset`` posterior, already computed); unchanged without a grid (no overlap)."""
    if grid is None:
        return fix
    m, c = offset if offset is not None else grid.posterior(np.array(fix.position) - shift, np.array(fix.cov))
    return RelativeFix((float(m[0] + shift[0]), float(m[1] + shift[1])),
                       ((float(c[0, 0]), float(c[0, 1])), (float(c[1, 0]), float(c[1, 1]))), fix.aps_used)


def alignment(own: CellMap, peer: CellMap, mean: Array, cov: Array, R: Array) -> Alignment | None:
    """The maps' evidence about the offset around the Eq. 11 estimate ``(mean, cov)``; None when
    they never overlap by ``MIN_PAIRS`` cells (the AP-only answer stands)."""
    half = float(np.clip(3.0 * math.sqrt(float(np.linalg.eigvalsh(cov)[-1])), HALF_MIN, HALF_MAX))
    d = np.linspace(-half, half, GRID)
    xs, ys = d + mean[0], d + mean[1]
    llr, pairs = log_likelihood_ratio(own, peer, xs, ys, R)
    if pairs.max(initial=0) < MIN_PAIRS:
        return None
    gx, gy = np.meshgrid(xs, ys)  # rows follow ys, as llr's
    offsets = np.column_stack([gx.ravel(), gy.ravel()])
    return Alignment(offsets, np.where(pairs >= MIN_PAIRS, llr, 0.0).ravel(), float(d[1] - d[0]))
