"""Prior mean functions of the RSSI GP.

``constant`` (the paper): the sample mean of the RSSI, fixed at fit time.

``path_loss`` (beyond the paper; Miyagusuku et al., RAS 2018, use path-loss means for GP radio
maps): the log-distance model of Eq. 12 without its random terms,

    m(x) = A - 10 eta log10(max(|x - c|, d0)),

with (A, eta, c) fitted by multi-start robust nonlinear least squares (``soft_l1`` loss) so that
the posterior mean peaks near the source even where the robot never drove.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

Array = NDArray[np.float64]
MeanName = Literal["constant", "path_loss"]

D0 = 0.02  # m: near-field clip of the mean; below one HGP finest cell at the defaults
ETA_BOUNDS = (1.0, 6.0)
MIN_PATH_LOSS_SAMPLES = 8
LN10 = np.log(10.0)


@dataclass(frozen=True)
class MeanFunction:
    """A fitted prior mean: ``kind`` with parameters ``(A, eta, cx, cy)`` or ``(c,)``."""

    kind: MeanName
    params: tuple[float, ...]
    source_var: float = float("inf")  # m^2, per axis: Gauss-Newton covariance of c (path loss)

    def __call__(self, P: Array) -> Array:
        """Mean at points ``P`` of shape ``(n, 2)``; returns shape ``(n,)``."""
        if self.kind == "constant":
            return np.full(len(P), self.params[0])
        A, eta, cx, cy = self.params
        d = np.hypot(P[:, 0] - cx, P[:, 1] - cy)
        return A - 10.0 * eta * np.log10(np.maximum(d, D0))

    def grid(self, xs: Array, ys: Array) -> Array:
        """Mean on the grid ``xs x ys``, shape ``(len(ys), len(xs))`` (row = y)."""
        if self.kind == "constant":
            return np.full((len(ys), len(xs)), self.params[0])
        A, eta, cx, cy = self.params
        d2 = (ys[:, None] - cy) ** 2 + (xs[None, :] - cx) ** 2
        # 10 log10(d) = 5 log10(d^2): one log, no sqrt
        return A - 5.0 * eta * np.log10(np.maximum(d2, D0 * D0))

    def grad(self, P: Array) -> Array:
        """Gradient w.r.t. position, shape ``(n, 2)``; zero inside the near-field clip."""
        if self.kind == "constant":
            return np.zeros_like(P)
        _, eta, cx, cy = self.params
        diff = P - np.array([cx, cy])
        d2 = (diff**2).sum(1)
        coef = np.where(d2 > D0 * D0, -10.0 * eta / (LN10 * np.maximum(d2, D0 * D0)), 0.0)
        return coef[:, None] * diff

    @property
    def source(self) -> tuple[float, float] | None:
        """The fitted source position (path-loss only)."""
        return (self.params[2], self.params[3]) if self.kind == "path_loss" else None


def fit_constant(y: Array) -> MeanFunction:
    return MeanFunction("constant", (float(np.mean(y)),))


# Prior on the exponent, eta ~ N(3, 0.5^2) (indoor propagation is typically 2-4): from a short
# path, (A, eta, c) trade off against each other and eta alone runs to a bound without it.
ETA_PRIOR = (3.0, 0.5)


def _residual(p: Array, X: Array, y: Array) -> Array:
    A, eta, cx, cy = p
    d = np.maximum(np.hypot(X[:, 0] - cx, X[:, 1] - cy), D0)
    prior = np.sqrt(len(X)) * (eta - ETA_PRIOR[0]) / ETA_PRIOR[1]
    return np.append(A - 10.0 * eta * np.log10(d) - y, prior)


def _jacobian(p: Array, X: Array, y: Array) -> Array:
    _, eta, cx, cy = p
    dx, dy = X[:, 0] - cx, X[:, 1] - cy
    d2 = np.maximum(dx * dx + dy * dy, D0 * D0)
    inside = (dx * dx + dy * dy) > D0 * D0
    J = np.zeros((len(X) + 1, 4))
    J[:-1, 0] = 1.0
    J[:-1, 1] = -10.0 * np.log10(np.sqrt(d2))
    g = np.where(inside, 10.0 * eta / (LN10 * d2), 0.0)  # d/dc of -10 eta log10 |x - c|
    J[:-1, 2] = g * dx
    J[:-1, 3] = g * dy
    J[-1, 1] = np.sqrt(len(X)) / ETA_PRIOR[1]
    return J


def fit_path_loss(
    X: Array, y: Array, *, f_scale: float = 3.0, search_margin: float = 3.0,
    previous: MeanFunction | None = None,
) -> MeanFunction:
    """Robust multi-start fit of the path-loss mean; falls back to constant on too few samples.

    Starts: the previous fit (warm start), the strongest sample, the RSSI-weighted centroid and
    four points around the path's centre. The source is bounded to the samples' bounding box
    grown by ``search_margin`` metres.
    """
    if len(X) < MIN_PATH_LOSS_SAMPLES or np.ptp(X, axis=0).max() < 1e-6:
        return fit_constant(y)
    lo = X.min(0) - search_margin
    hi = X.max(0) + search_margin
    w = np.exp((y - y.max()) / 3.0)
    centroid = (w[:, None] * X).sum(0) / w.sum()
    mid = 0.5 * (X.min(0) + X.max(0))
    span = np.maximum(np.ptp(X, axis=0), 0.5)
    starts = [X[np.argmax(y)], centroid]
    starts += [mid + span * np.array(o) for o in ((1, 0), (-1, 0), (0, 1), (0, -1))]
    if previous is not None and previous.kind == "path_loss":
        starts.insert(0, np.array(previous.params[2:]))
    best = None
    for c0 in starts:
        c0 = np.clip(c0, lo + 1e-6, hi - 1e-6)
        d0 = np.maximum(np.hypot(*(X - c0).T), D0)
        # with c fixed the model is linear in (A, eta): solve that for the start
        G = np.column_stack([np.ones(len(X)), -10.0 * np.log10(d0)])
        (A0, eta0), *_ = np.linalg.lstsq(G, y, rcond=None)
        eta0 = float(np.clip(eta0, ETA_BOUNDS[0] + 1e-6, ETA_BOUNDS[1] - 1e-6))
        p0 = np.array([A0, eta0, c0[0], c0[1]])
        res = least_squares(
            _residual, p0, jac=_jacobian, args=(X, y), loss="soft_l1", f_scale=f_scale,
            bounds=([-np.inf, ETA_BOUNDS[0], lo[0], lo[1]], [np.inf, ETA_BOUNDS[1], hi[0], hi[1]]),
            max_nfev=200,
        )
        if best is None or res.cost < best.cost - 1e-12:
            best = res
    assert best is not None
    # Gauss-Newton covariance sigma^2 (J^T J)^-1 of the source, sigma from a robust (MAD) scale
    J = _jacobian(best.x, X, y)
    resid = _residual(best.x, X, y)[:-1]
    sigma = 1.4826 * float(np.median(np.abs(resid - np.median(resid))))
    try:
        cov = np.linalg.inv(J.T @ J + 1e-9 * np.eye(4)) * max(sigma, 1e-3) ** 2
        source_var = float(0.5 * (cov[2, 2] + cov[3, 3]))
    except np.linalg.LinAlgError:
        source_var = float("inf")
    return MeanFunction("path_loss", tuple(float(v) for v in best.x), source_var)


def fit_mean(kind: MeanName, X: Array, y: Array, previous: MeanFunction | None = None) -> MeanFunction:
    if kind == "constant":
        return fit_constant(y)
    return fit_path_loss(X, y, previous=previous)
