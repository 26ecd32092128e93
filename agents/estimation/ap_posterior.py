"""The AP position as a posterior: a log-distance mean with explicit basis functions and a GP residual.

Model (one AP, one robot's samples ``(x_i, y_i)`` in its own frame)::

    y_i = d0 + eta g_i(c) + f(x_i) + e_i,     g_i(c) = -10 log10 max(|x_i - c|, D_MIN)

with ``f ~ GP(0, k)``, ``e ~ N(0, s_n^2)`` (together: ``y | beta, c ~ N(H beta, K)``), the weights
``beta = (d0, eta) ~ N(b, B)`` and ``c`` uniform over a box. For a fixed ``c`` the weights are
linear, so they integrate out in closed form (Rasmussen & Williams, GPML Sec. 2.7, Eq. 2.43)::

    y | c ~ N(H b, K + H B H^T)
    log p(y | c) = -1/2 (y^T K^-1 y + b^T B^-1 b - r^T A^-1 r)
                   - 1/2 (log|K| + log|B| + log|A|) - M/2 log 2 pi
    A = B^-1 + H^T K^-1 H,   r = B^-1 b + H^T K^-1 y          (Woodbury / determinant lemma)

and ``beta | y, c ~ N(A^-1 r, A^-1)``. Everything about ``K`` enters through ``y^T K^-1 y``,
``1^T K^-1 y``, ``1^T K^-1 1`` (computed once) and, per candidate ``c``, ``g^T K^-1 y``,
``g^T K^-1 1`` and ``g^T K^-1 g``: one triangular product for all candidates of a level.

The log posterior of ``c`` is evaluated on HGP's coarse-to-fine grids: level 1 covers the whole
prior box; each finer level covers the cells whose log posterior is within ``LOG_WINDOW`` of the previous
level's best (plus one cell), so a second mode is never cut away; the levels stop once the next
window would not shrink (``REFINE_MIN_SHRINK``): a grid that spans the posterior resolves it, and
a finer one over the same window would repeat it. The estimate is the
posterior mean (minimum mean-square error) with its 2x2 covariance, from the finest level.

Model evidence (robustness): the log-distance part competes with a model without it (constant
mean plus the same GP). When the data cannot tell them apart the reported posterior is their
mixture, i.e. wide, instead of a confident wrong peak.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from scipy import sparse
from scipy.linalg import blas, cho_solve, lapack

from swarm.errors import EstimationError
from swarm.frames import frame_to_world, to_frame

Array = NDArray[np.float64]
LOG_2PI = float(np.log(2.0 * np.pi))
D_MIN = 0.05  # m: near-field clip of the log-distance model
# A finer level covers every cell within LOG_WINDOW nats of the best one: a coarse grid samples a
# sharp posterior between its peaks, so its mass alone would cut true modes away.
LOG_WINDOW = 12.0
# A finer level is only worth its cost where it is finer: once the window it would cover is at
# least REFINE_MIN_SHRINK of the current one on both axes (the posterior already spans it), the
# next grid repeats this one up to sub-cell shifts, and the levels stop there.
REFINE_MIN_SHRINK = 0.8
PRIOR_PATH_LOSS = 0.99  # prior probability of the log-distance model against "no path loss": radio does fade
JITTER = 1e-9
# Single precision for the candidates' quadratic forms (DenseNoise.quad_rows_single, 2.2x faster
# here): the single-precision part of a form is within SINGLE_REL_ERR of the whole (measured at
# M = 300: 1.5e-7, centred; a bound 13x above that), and a level is computed again in double
# precision if that could move a log posterior that counts by more than SINGLE_MAX_NATS (a
# candidate's weight by 1 %: far below what the grid's cells resolve).
SINGLE_REL_ERR = 2e-6
SINGLE_MAX_NATS = 1e-2
ROWS_KEPT = 2  # log-distance grids one DistanceRows keeps: level 1 (every model and round shares it) and one more
COVER = 0.95  # the reported ellipse's level
Q95 = 5.991  # chi-square(2) 95 % quantile
MASS_MIN_CELLS = 50.0  # effective number of grid cells (1 / sum w^2) for a resolved 95 % quantile
MASS_SCALE = (0.25, 4.0)  # bounds of the covariance scale
START_MIN_FRAC = 0.25  # the start's range is at least this share of the arena (arena_prior)
# an AP may sit in the arena's walls or just beyond them (a surveyed receiver of the 18 m BLE floor
# is at 18.12 m): its range is the arena grown by this share of its size on each side
AP_MARGIN_FRAC = 0.05


@dataclass(frozen=True)
class Gaussian2:
    """A 2-D Gaussian ``N(mean, cov)``."""

    mean: Array
    cov: Array


# Channel weights prior: eta ~ N(3, 0.3^2) (indoor exponents are 2-4), d0 broad (dBm at 1 m).
ETA_PRIOR = (3.0, 0.3)
D0_PRIOR = (-30.0, 50.0)
BASE_PRIOR = Gaussian2(np.array([D0_PRIOR[0], ETA_PRIOR[0]]),
                       np.diag([D0_PRIOR[1] ** 2, ETA_PRIOR[1] ** 2]))


@dataclass(frozen=True)
class PriorBox:
    """Prior of the AP offset ``c = center + a - s`` along axes rotated by ``heading``, with ``a``
    uniform within ``+/- half`` (where the AP may be) and ``s`` uniform within ``+/- start_half``
    (where the robot may have started): per axis the convolution of two uniforms, a trapezoid.
    ``start_half = 0`` is the uniform box ``center +/- half``.

    A robot in a known arena has exactly this prior in its own frame: the AP lies in the arena,
    and so does the start, wherever the path since then allows. A uniform box twice the arena's
    size instead puts most of its mass where no AP can be, and a posterior that is still mostly
    prior (4-8 dB of shadowing) reports ellipses that hold the truth far more than 95 % of the time.
    """

    center: Array
    half: Array
    heading: float = 0.0
    start_half: Array = field(default_factory=lambda: np.zeros(2))

    def _local(self, C: Array) -> Array:
        c, s = np.cos(self.heading), np.sin(self.heading)
        d = C - self.center
        return np.column_stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]])

    def log_density(self, C: Array) -> Array:
        u = np.abs(self._local(C))
        a, s = self.half, self.start_half
        # per axis: the overlap of [u - a, u + a] with [-s, s], over the two widths (s = 0: uniform)
        overlap = np.clip(np.minimum(u + a, s) - np.maximum(u - a, -s), 0.0, None)
        dens = np.where(s > 0, overlap / np.maximum(4.0 * a * s, 1e-300),
                        (u <= a + 1e-12) / (2.0 * a))
        with np.errstate(divide="ignore"):
            return np.log(dens).sum(1)

    def bounds(self) -> tuple[Array, Array]:
        """Axis-aligned centre and half-size of the rotated support."""
        c, s = abs(np.cos(self.heading)), abs(np.sin(self.heading))
        hx, hy = self.half + self.start_half
        return self.center.copy(), np.array([c * hx + s * hy, s * hx + c * hy])

    def moments(self) -> Gaussian2:
        c, s = np.cos(self.heading), np.sin(self.heading)
        R = np.array([[c, -s], [s, c]])
        return Gaussian2(self.center.copy(), R @ np.diag((self.half**2 + self.start_half**2) / 3.0) @ R.T)


def arena_prior(arena: Array, frame_heading: float, path: Array) -> PriorBox:
    """The AP's prior in a robot's own frame (its start is the origin) in an arena of width and
    height ``arena``, axis-aligned with the common reference (own frame = common rotated by
    ``frame_heading``): the AP anywhere in the arena (grown by ``AP_MARGIN_FRAC``), the start
    anywhere the ``path`` (own-frame positions) leaves room for."""
    own = (0.0, 0.0, frame_heading)  # the own frame's pose in the arena's axes, from its start
    local = frame_to_world(own, path)
    lo, hi = np.minimum(local.min(0), 0.0), np.maximum(local.max(0), 0.0)
    # a path wider than the arena (odometry drift, a loose arena): keep a start range anyway
    start = np.maximum(arena - (hi - lo), START_MIN_FRAC * arena)
    mid = 0.5 * (lo + hi)
    return PriorBox(np.array(to_frame(own, mid[0], mid[1])), (0.5 + AP_MARGIN_FRAC) * arena,
                    -frame_heading, 0.5 * start)


# ----------------------------------------------------------------------------- noise models


class Noise(Protocol):
    """``K`` (the covariance of ``y`` given the mean): solves and quadratic forms."""

    logdet: float

    def solve(self, v: Array) -> Array: ...

    def quad_rows(self, G: Array) -> Array: ...

    def quad_rows_single(self, G: Array, v: Array, oko: float) -> Array: ...


class DenseNoise:
    """Any SPD ``K`` through its Cholesky factor."""

    def __init__(self, K: Array) -> None:
        K = np.array(K, dtype=float)
        K[np.diag_indices(len(K))] += JITTER
        try:
            self.L = np.linalg.cholesky(K)
        except np.linalg.LinAlgError:
            raise EstimationError("noise covariance: expected positive definite, got a failed Cholesky") from None
        self.logdet = float(2.0 * np.log(np.diag(self.L)).sum())
        self._Linv: Array | None = None
        self._Linv32: NDArray[np.float32] | None = None

    def solve(self, v: Array) -> Array:
        return cho_solve((self.L, True), v, check_finite=False)

    def quad_rows(self, G: Array) -> Array:
        """``diag(G K^-1 G^T) = |L^-1 g_i|^2`` for candidate rows ``G`` of shape (n, M): one
        triangular product for all candidates with ``L^-1`` (formed once per ``K``, M^3 / 3
        flops, and reused by every level: a triangular product runs at matrix-product speed, a
        solve with many right-hand sides 1.1-1.8x slower here)."""
        Z = blas.dtrmm(1.0, self._linv(), G.T, lower=1)
        return np.einsum("ij,ij->j", Z, Z)

    def _linv(self) -> Array:
        """``L^-1``, formed on first use."""
        if self._Linv is None:
            self._Linv, info = lapack.dtrtri(self.L, lower=1)
            if info != 0:
                raise EstimationError(f"noise covariance: expected an invertible factor, got dtrtri info {info}")
        return self._Linv

    def quad_rows_single(self, G: Array, v: Array, oko: float) -> Array:
        """:meth:`quad_rows` with the triangular product in single precision (2.2x faster here).
        Each row is split into its mean and the rest, ``g = m 1 + h``: ``g K^-1 g = m^2 1 K^-1 1
        + 2 m h.K^-1 1 + h K^-1 h``, the first two in double (``v = K^-1 1``, ``oko = 1 K^-1 1``),
        only the smaller ``h K^-1 h`` in single. The caller bounds the error (:func:`_single_ok`)
        and falls back to :meth:`quad_rows` where it could matter."""
        if self._Linv32 is None:
            self._Linv32 = self._linv().astype(np.float32)
        m = G.mean(1)
        H = G - m[:, None]
        Z = blas.strmm(1.0, self._Linv32, H.T.astype(np.float32), lower=1)
        return m * m * oko + 2.0 * m * (H @ v) + np.einsum("ij,ij->j", Z, Z, dtype=np.float64)


class CellNoise:
    """``K = s_iid^2 I + s_shared^2 Z Z^T`` with ``Z`` the sample-to-cell indicator: samples in
    one cell share a draw (block diagonal; Sherman-Morrison per block)."""

    def __init__(self, cells: NDArray[np.int64], var_iid: float, var_shared: float) -> None:
        _, group, counts = np.unique(cells, return_inverse=True, return_counts=True)
        m = len(cells)
        self.Z = sparse.csr_matrix((np.ones(m), (np.arange(m), group.reshape(-1))), shape=(m, len(counts)))
        self.var_iid = var_iid
        self.d = var_shared / (var_iid + counts * var_shared)
        self.logdet = float(m * np.log(var_iid) + np.log1p(counts * var_shared / var_iid).sum())

    def solve(self, v: Array) -> Array:
        return (v - self.Z @ (self.d * (self.Z.T @ v))) / self.var_iid

    def quad_rows(self, G: Array) -> Array:
        S = np.asarray((self.Z.T @ G.T).T)
        return ((G * G).sum(1) - (S * S) @ self.d) / self.var_iid

    def quad_rows_single(self, G: Array, v: Array, oko: float) -> Array:
        return self.quad_rows(G)  # sparse: already cheap


# ----------------------------------------------------------------------------- posterior


def log_distance(C: Array, X: Array) -> Array:
    """``g(c) = -10 log10 max(|x - c|, D_MIN)`` for candidates ``C`` (n, 2) and samples ``X`` (M, 2)."""
    # |c - x|^2 = |c|^2 + |x|^2 - 2 c.x: one GEMM instead of four passes over the (n, M) array
    d2 = C @ (-2.0 * X.T)
    d2 += (C * C).sum(1)[:, None]
    d2 += (X * X).sum(1)[None, :]
    np.maximum(d2, D_MIN * D_MIN, out=d2)  # also clips the rounding of the expansion at x = c
    np.log(d2, out=d2)
    d2 *= -5.0 / np.log(10.0)  # 10 log10 d = 5 log10 d^2
    return d2


class DistanceRows:
    """The log-distance rows (:func:`log_distance`) of one sample set ``X``, per candidate grid,
    for the posteriors that share the samples: every residual model and hyperparameter round of a
    refit evaluates the same level-1 grid, and its rows cost half as much as its quadratic forms."""

    def __init__(self, X: Array) -> None:
        self.X = np.asarray(X, float).reshape(-1, 2)
        self._rows: dict[bytes, Array] = {}

    def of(self, C: Array) -> Array:
        """The rows of grid ``C``: computed once (read them only)."""
        key = C.tobytes()  # exact: a grid is the same only to the bit
        hit = self._rows.get(key)
        if hit is None:
            hit = log_distance(C, self.X)
            if len(self._rows) < ROWS_KEPT:
                self._rows[key] = hit
        return hit


@dataclass(frozen=True)
class _Stats:
    """The data's sufficient statistics under ``K``: ``yky = y^T K^-1 y``, ``oky = 1^T K^-1 y``,
    ``oko = 1^T K^-1 1``."""

    yky: float
    oky: float
    oko: float
    u: Array  # K^-1 y
    v: Array  # K^-1 1
    logdet: float
    M: int


def _stats(noise: Noise, y: Array) -> _Stats:
    u = noise.solve(y)
    v = noise.solve(np.ones_like(y))
    return _Stats(float(y @ u), float(u.sum()), float(v.sum()), u, v, noise.logdet, len(y))


@dataclass(frozen=True)
class _Candidates:
    """Per-candidate quadratic forms ``gky = g^T K^-1 y``, ``gko = g^T K^-1 1``, ``gkg = g^T K^-1 g``."""

    C: Array
    gky: Array
    gko: Array
    gkg: Array


def _candidates(C: Array, G: Array, noise: Noise, st: _Stats, single: bool) -> _Candidates:
    return _Candidates(C, G @ st.u, G @ st.v, noise.quad_rows_single(G, st.v, st.oko) if single else noise.quad_rows(G))


def _single_ok(cand: _Candidates, logw: Array, b_mean: Array, b_cov: Array) -> bool:
    """Whether single-precision forms move no log posterior that counts (within LOG_WINDOW + 1
    nats of the best: the rest weigh below e^-13 of it) by more than SINGLE_MAX_NATS:
    ``d logp / d gkg = -(m_eta^2 + (A^-1)_22) / 2`` (``gkg`` enters through ``a22``)."""
    if not np.isfinite(logw).any():
        return False
    near = logw >= logw.max() - LOG_WINDOW - 1.0
    slope = 0.5 * (b_mean[near, 1] ** 2 + b_cov[near, 1, 1])
    bound = slope * np.abs(cand.gkg[near]) * SINGLE_REL_ERR
    return bool(np.all(np.isfinite(bound)) and bound.max() <= SINGLE_MAX_NATS)


def _weights_given_c(cand: _Candidates, st: _Stats, prior: Gaussian2) -> tuple[Array, Array, Array]:
    """``log p(y | c)`` (GPML Eq. 2.43) and the weights' posterior ``N(A^-1 r, A^-1)`` per candidate."""
    P = np.linalg.inv(prior.cov)
    Pb = P @ prior.mean
    a11 = P[0, 0] + st.oko
    a12 = P[0, 1] + cand.gko
    a22 = P[1, 1] + cand.gkg
    r1 = Pb[0] + st.oky
    r2 = Pb[1] + cand.gky
    det = a11 * a22 - a12 * a12
    # A^-1 in closed form (2 x 2), vectorized over candidates
    i11, i12, i22 = a22 / det, -a12 / det, a11 / det
    m1 = i11 * r1 + i12 * r2
    m2 = i12 * r1 + i22 * r2
    quad = st.yky + prior.mean @ Pb - (r1 * m1 + r2 * m2)
    logdet_B = float(np.linalg.slogdet(prior.cov)[1])
    logp = -0.5 * quad - 0.5 * (st.logdet + logdet_B + np.log(det)) - 0.5 * st.M * LOG_2PI
    mean = np.column_stack([m1, m2])
    cov = np.stack([np.column_stack([i11, i12]), np.column_stack([i12, i22])], axis=1)
    return logp, mean, cov


def log_evidence_constant(st: _Stats, prior: Gaussian2) -> float:
    """``log p(y)`` of the model without path loss: ``y = d0 + f + e`` with ``d0`` from ``prior``."""
    b, B = float(prior.mean[0]), float(prior.cov[0, 0])
    a = 1.0 / B + st.oko
    r = b / B + st.oky
    quad = st.yky + b * b / B - r * r / a
    return float(-0.5 * quad - 0.5 * (st.logdet + np.log(B) + np.log(a)) - 0.5 * st.M * LOG_2PI)


@dataclass(frozen=True)
class Level:
    """One grid level: its axes and normalized posterior weights (row = y), for review."""

    xs: Array
    ys: Array
    weights: Array


@dataclass(frozen=True)
class ApPosterior:
    """The AP posterior in the robot's own frame, and what the samples say about the channel."""

    mean: Array
    cov: Array
    beta: Gaussian2  # (d0, eta) | y under the prior used
    own_beta: Gaussian2  # (d0, eta) | y under BASE_PRIOR: this robot's own evidence (gossiped)
    p_path_loss: float  # posterior probability of the log-distance model
    log_evidence: float
    mode: Array  # the best grid point of the finest level (MAP of the log-distance model)
    levels: tuple[Level, ...] = field(default=())
    discrepancy: Array | None = None  # the model-discrepancy covariance included in ``cov`` (m^2)

    @property
    def var(self) -> float:
        """Per-axis variance (m^2), the scalar of Eq. 9."""
        return float(0.5 * np.trace(self.cov))

    @property
    def model_var(self) -> float:
        """Per-axis variance the log-distance model alone claims (without the discrepancy)."""
        extra = 0.0 if self.discrepancy is None else float(0.5 * np.trace(self.discrepancy))
        return self.var - extra


def _grid(center: Array, half: Array, n: int) -> tuple[Array, Array, Array]:
    xs = np.linspace(center[0] - half[0], center[0] + half[0], n)
    ys = np.linspace(center[1] - half[1], center[1] + half[1], n)
    gx, gy = np.meshgrid(xs, ys)
    return xs, ys, np.column_stack([gx.ravel(), gy.ravel()])


def _next_window(C: Array, logw: Array, cell: Array, center: Array, half: Array) -> tuple[Array, Array]:
    """Bounding box of the cells within LOG_WINDOW of the best, grown by one cell."""
    keep = C[logw >= logw.max() - LOG_WINDOW]
    lo = np.maximum(keep.min(0) - cell, center - half)
    hi = np.minimum(keep.max(0) + cell, center + half)
    return 0.5 * (lo + hi), np.maximum(0.5 * (hi - lo), cell)


def _moments(C: Array, w: Array, cell: Array) -> Gaussian2:
    m = w @ C
    d = C - m
    cov = (w[:, None] * d).T @ d + np.diag(cell**2 / 12.0)  # cell quantization
    return Gaussian2(m, 0.5 * (cov + cov.T))


def _mass_matched(g: Gaussian2, C: Array, w: Array) -> Gaussian2:
    """``g`` (the grid posterior's moments) with its covariance scaled so that its 95 % ellipse
    holds 95 % of the grid posterior's mass. A posterior cut by the prior box is flatter than a
    Gaussian: its moment-matched ellipse reaches past the box's corners and holds all of it
    (coverage 1.00 at 4-8 dB of shadowing); a heavy-tailed one needs the opposite. Only for a
    posterior spread over many cells (a peak within a few cells has no resolved quantile)."""
    if 1.0 / float(np.sum(w * w)) < MASS_MIN_CELLS:
        return g
    d = C - g.mean
    m2 = np.einsum("ni,ij,nj->n", d, np.linalg.inv(g.cov), d)
    order = np.argsort(m2)
    q = float(m2[order][min(int(np.searchsorted(np.cumsum(w[order]), COVER)), len(w) - 1)])
    return Gaussian2(g.mean, float(np.clip(q / Q95, MASS_SCALE[0], MASS_SCALE[1])) * g.cov)


def _mix_beta(w: Array, mean: Array, cov: Array) -> Gaussian2:
    m = w @ mean
    d = mean - m
    c = np.einsum("n,nij->ij", w, cov) + (w[:, None] * d).T @ d
    return Gaussian2(m, 0.5 * (c + c.T))


def ap_posterior(X: Array, y: Array, noise: Noise, box: PriorBox, prior: Gaussian2 = BASE_PRIOR,
                 *, grid: int = 30, levels: int = 4, model_choice: bool = True,
                 min_shrink: float = REFINE_MIN_SHRINK, rows: DistanceRows | None = None,
                 single: bool = True) -> ApPosterior:
    """Posterior of the AP position ``c`` from samples ``(X, y)`` with covariance ``noise``,
    on at most ``levels`` grids (fewer where the next window would keep ``min_shrink`` of this one).

    ``prior`` is the Gaussian prior of ``(d0, eta)`` (the fused channel prior); the returned
    ``own_beta`` is computed under :data:`BASE_PRIOR` on the same grids, so it carries only this
    robot's samples. ``model_choice=False`` trusts the log-distance model unconditionally.
    ``rows``: the samples' log-distance rows, shared with other posteriors of the same ``X``.
    ``single``: the candidates' quadratic forms in single precision where that is safe
    (:func:`_single_ok`), else in double.
    """
    X = np.asarray(X, float).reshape(-1, 2)
    y = np.asarray(y, float).reshape(-1)
    if len(y) < 2 or len(X) != len(y):
        raise EstimationError(f"ap_posterior: expected >= 2 samples with positions, got {len(y)} / {len(X)}")
    if rows is None:
        rows = DistanceRows(X)
    elif rows.X.shape != X.shape:
        raise EstimationError(f"ap_posterior: expected rows of the {X.shape} samples, got {rows.X.shape}")
    st = _stats(noise, y)
    center, half = box.bounds()
    trace: list[Level] = []
    log_z = -np.inf  # log p(y | path loss), refined level by level
    log_outside = -np.inf  # log evidence of the previous levels' cells outside the current window
    for k in range(levels):
        xs, ys, C = _grid(center, half, grid)
        cell = np.array([xs[1] - xs[0], ys[1] - ys[0]])
        G = rows.of(C)
        cand = _candidates(C, G, noise, st, single)
        logp, b_mean, b_cov = _weights_given_c(cand, st, prior)
        log_prior = box.log_density(C)
        logw = logp + log_prior
        if single and not _single_ok(cand, logw, b_mean, b_cov):
            cand = _candidates(C, G, noise, st, False)
            logp, b_mean, b_cov = _weights_given_c(cand, st, prior)
            logw = logp + log_prior
        log_area = float(np.log(cell[0] * cell[1]))
        if np.isfinite(logw).any():
            top = float(logw.max())
            w = np.exp(logw - top)
            total = float(w.sum())
            w /= total
            # in log space: an evidence of 300 samples is far below the smallest double
            log_z = float(np.logaddexp(log_outside, top + np.log(total) + log_area))
        else:
            w, log_z = np.full(len(C), 1.0 / len(C)), -np.inf
        trace.append(Level(xs, ys, w.reshape(len(ys), len(xs))))
        if k == levels - 1:
            break
        new_center, new_half = _next_window(C, logw, cell, center, half)
        if (new_half >= min_shrink * half).all():
            break
        inside = (np.abs(C - new_center) <= new_half + 1e-12).all(1)
        tail = float(w[~inside].sum())
        log_outside = log_z + np.log(tail) if tail > 0 and np.isfinite(log_z) else -np.inf
        center, half = new_center, new_half
    post = _mass_matched(_moments(C, w, cell), C, w)
    beta = _mix_beta(w, b_mean, b_cov)
    logp0, m0, c0 = _weights_given_c(cand, st, BASE_PRIOR)
    w0 = np.exp(logp0 - logp0.max()) * (logw > -np.inf)
    own = _mix_beta(w0 / w0.sum(), m0, c0) if w0.sum() > 0 else BASE_PRIOR
    p1 = 1.0
    if model_choice:
        log_z0 = log_evidence_constant(st, prior)
        l1 = np.log(PRIOR_PATH_LOSS) + log_z
        l0 = np.log(1.0 - PRIOR_PATH_LOSS) + log_z0
        p1 = float(np.exp(l1 - np.logaddexp(l1, l0)))
    if p1 < 1.0:
        flat = box.moments()
        m = p1 * post.mean + (1 - p1) * flat.mean
        d1, d0 = post.mean - m, flat.mean - m
        cov = p1 * (post.cov + np.outer(d1, d1)) + (1 - p1) * (flat.cov + np.outer(d0, d0))
        post = Gaussian2(m, 0.5 * (cov + cov.T))
    return ApPosterior(post.mean, post.cov, beta, own, p1, float(log_z), C[int(np.argmax(logw))].copy(),
                       tuple(trace))


def mixture(parts: list[tuple[float, ApPosterior]]) -> ApPosterior:
    """The mixture of weighted posteriors (weights summing to 1), moment-matched: the mean of the
    means, the covariance of the mixture (the models' covariances and the spread of their means,
    which counts as discrepancy too); the channel, mode and levels of the heaviest part."""
    if len(parts) == 1:
        return parts[0][1]
    w = np.array([p[0] for p in parts])
    means = np.array([p[1].mean for p in parts])
    mean = w @ means
    d = means - mean
    between = (w[:, None] * d).T @ d
    cov = sum(wi * p.cov for wi, p in parts) + between
    disc = sum(wi * (p.discrepancy if p.discrepancy is not None else np.zeros((2, 2))) for wi, p in parts)
    heavy = parts[int(np.argmax(w))][1]
    return replace(heavy, mean=mean, cov=cov, discrepancy=disc + between)
