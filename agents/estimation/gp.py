"""Gaussian-process regression of RSSI over 2-D positions (paper Sec. IV-A).

Pure numpy/scipy. Notation follows Rasmussen & Williams (2006), Algorithm 2.1:
``L = chol(K + noise I)``, ``alpha = L^T \\ (L \\ (y - m(X)))``,
posterior mean ``mu(x) = m(x) + k(x, X) alpha`` (paper Eq. 2) and variance
``var(x) = k(x, x) - v^T v`` with ``v = L \\ k(X, x)`` (paper Eq. 3), and log marginal likelihood
``-1/2 r^T alpha - sum(log diag L) - M/2 log 2 pi`` (R&W Eq. 2.30).

Training-set bound: at ``max_samples`` a new sample evicts the older sample of the closest pair
(spatial thinning): the set stays spread over the path, the newest sample is always kept, and the
choice is deterministic. Additions and evictions update the Cholesky factor in O(M^2).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import get_args

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import cho_solve, lapack, solve_triangular
from scipy.optimize import minimize

from agents.estimation.kernels import (
    KernelName,
    kernel,
    kernel_and_grads,
    kernel_from_sqdist,
    kernel_grad_x,
    rbf_factor,
    sqdist,
)
from agents.estimation.mean import MeanFunction, MeanName, fit_mean
from swarm.errors import EstimationError

Array = NDArray[np.float64]
JITTER = 1e-9
LOG_2PI = np.log(2.0 * np.pi)
# bounds in natural units: signal variance (dB^2), length scale (m), noise variance (dB^2)
BOUNDS = ((1e-2, 1e4), (0.03, 20.0), (1e-2, 1e3))


@dataclass(frozen=True)
class Hyper:
    signal_var: float = 16.0
    length: float = 0.5
    noise_var: float = 4.0

    def log(self) -> Array:
        return np.log([self.signal_var, self.length, self.noise_var])

    @staticmethod
    def from_log(theta: Array) -> Hyper:
        s, ell, n = np.exp(theta)
        return Hyper(float(s), float(ell), float(n))


@dataclass(frozen=True)
class LogNormal:
    """``log v ~ N(log median, log_std^2)``."""

    median: float
    log_std: float

    def log_density(self, log_v: float) -> tuple[float, float]:
        """Log density (up to a constant) and its derivative w.r.t. ``log v``."""
        z = (log_v - np.log(self.median)) / self.log_std
        return -0.5 * z * z, -z / self.log_std


@dataclass(frozen=True)
class HyperPrior:
    """Log-normal hyperpriors of the residual's length scale and signal std (dB); None: flat.

    A short path cannot identify a long correlation: for a Matern 1/2 field only
    ``signal_var / length`` is learnt from a patch smaller than the length (fixed-domain
    asymptotics), and a field whose slow part the AP's position absorbs looks like no field at
    all. What the field does beyond the patch must come from prior knowledge, such as indoor
    shadowing's few dB over 1-5 m (Gudmundson 1991)."""

    length: LogNormal | None = None
    signal_std: LogNormal | None = None

    def log_density(self, theta: Array) -> tuple[float, Array]:
        """Log density (up to a constant) and its gradient w.r.t. ``theta = log(s2, l, n2)``."""
        lp, g = 0.0, np.zeros(3)
        if self.signal_std is not None:
            # log s2 = 2 log s: a log-normal std is a log-normal variance, median^2, 2 log_std
            var = LogNormal(self.signal_std.median**2, 2.0 * self.signal_std.log_std)
            lp, g[0] = var.log_density(theta[0])
        if self.length is not None:
            lp_l, g[1] = self.length.log_density(theta[1])
            lp += lp_l
        return lp, g


def log_marginal_likelihood(
    kind: KernelName, r2: Array, r: Array, theta: Array, with_grad: bool = True,
    extra: Array | None = None, noise_scale: Array | None = None,
) -> tuple[float, Array]:
    """LML and its gradient w.r.t. ``theta = log(signal_var, length, noise_var)``.

    ``r2`` holds the training inputs' pairwise squared distances (computed once per fit).
    ``extra`` is a fixed covariance added to ``K``: ``H B H^T`` for explicit basis functions
    with a Gaussian prior on their weights (R&W Eq. 2.43; ``r`` is then ``y - H b``).
    ``noise_scale`` multiplies the noise variance per sample (``1 / w`` for merged samples).
    Gradient: ``d LML / d theta_j = 1/2 tr((alpha alpha^T - K^{-1}) dK/dtheta_j)``
    (R&W Eq. 5.9); every dK is symmetric, so the trace is an elementwise sum.
    """
    s2, ell, n2 = np.exp(theta)
    M = len(r)
    K, dK_s, dK_l = kernel_and_grads(kind, r2, s2, ell)
    Kn = K.copy()
    scale = np.ones(M) if noise_scale is None else noise_scale
    Kn[np.diag_indices(M)] += n2 * scale + JITTER
    if extra is not None:
        Kn += extra
    L, info = lapack.dpotrf(Kn, lower=1, clean=1, overwrite_a=1)
    if info != 0:
        return -1e25, np.zeros(3)
    alpha = cho_solve((L, True), r, check_finite=False)
    lml = -0.5 * r @ alpha - np.log(np.diag(L)).sum() - 0.5 * M * LOG_2PI
    if not with_grad:
        return float(lml), np.zeros(3)
    Kinv, _ = lapack.dpotri(L, lower=1)  # lower triangle only (upper is zero): symmetrize
    Kinv += Kinv.T
    Kinv[np.diag_indices(M)] *= 0.5
    W = np.outer(alpha, alpha) - Kinv
    g = np.array([
        0.5 * np.vdot(W, dK_s),
        0.5 * np.vdot(W, dK_l),
        0.5 * n2 * float(np.diag(W) @ scale),
    ])
    return float(lml), g


def block_cv_log_score(kind: KernelName, X: Array, r: Array, hyper: Hyper, blocks: NDArray[np.int_],
                       extra: Array | None = None, noise_scale: Array | None = None) -> Array:
    """Held-out log predictive density of each block of ``r`` given all the others, per block
    (in the order of the sorted labels).

    R&W Eq. 5.12 with blocks instead of single points: with ``P = C^{-1}`` for the joint
    covariance ``C`` (kernel, noise, ``extra``), block ``b`` given the rest is Gaussian with
    precision ``P_bb`` and residual ``P_bb^{-1} (P r)_b``, so one inverse serves every block.
    Consecutive blocks of a path ask whether the model predicts a stretch it has not seen: a
    near-iid fit that explains correlated shadowing as noise predicts it too confidently.
    ``blocks`` labels each sample; ``extra`` and ``noise_scale`` as in
    :func:`log_marginal_likelihood`."""
    C = kernel(kind, X, X, hyper.signal_var, hyper.length)
    scale = np.ones(len(r)) if noise_scale is None else noise_scale
    C[np.diag_indices(len(r))] += hyper.noise_var * scale + JITTER
    if extra is not None:
        C += extra
    L, info = lapack.dpotrf(C, lower=1, clean=1, overwrite_a=1)
    labels = np.unique(blocks)
    if info != 0:
        return np.full(len(labels), -np.inf)
    P = cho_solve((L, True), np.eye(len(r)), check_finite=False)
    Pr = P @ r
    out = np.empty(len(labels))
    for k, b in enumerate(labels):
        idx = np.flatnonzero(blocks == b)
        Lb = np.linalg.cholesky(P[np.ix_(idx, idx)])
        z = solve_triangular(Lb, Pr[idx], lower=True, check_finite=False)  # e^T P_bb e = z^T z
        out[k] = -0.5 * z @ z + np.log(np.diag(Lb)).sum() - 0.5 * len(idx) * LOG_2PI
    return out


def fit_hyperparameters(
    kind: KernelName, X: Array, r: Array, start: Hyper, rng: np.random.Generator,
    restarts: int = 1, max_fit_samples: int | None = None, basis: tuple[Array, Array] | None = None,
    noise_scale: Array | None = None,
    bounds: tuple[tuple[float, float], ...] = BOUNDS, starts: tuple[Hyper, ...] = (),
    screen: bool = False, hyper_prior: HyperPrior | None = None,
) -> Hyper:
    """Maximize the LML with L-BFGS-B in log space from ``start`` plus random restarts.

    With ``max_fit_samples`` the LML is evaluated on an evenly spaced subset of that size (in
    path order): three hyperparameters need far fewer samples than the map, and the cost is cubic.
    ``basis = (H, B)`` marginalises explicit basis functions ``H`` (M x p) with weight covariance
    ``B``: ``r`` must then be the residual of their prior mean; ``noise_scale`` as in
    :func:`log_marginal_likelihood`. ``starts`` are further fixed
    starting points; ``screen`` optimizes only from the start with the best LML (one L-BFGS run
    instead of one per start). ``hyper_prior`` makes it the MAP estimate under that hyperprior.
    """
    if len(X) < 2:
        raise EstimationError(f"hyperparameter fit: expected >= 2 samples, got {len(X)}")
    if max_fit_samples is not None and len(X) > max_fit_samples:
        idx = np.linspace(0, len(X) - 1, max_fit_samples).round().astype(int)
        X, r = X[idx], r[idx]
        if noise_scale is not None:
            noise_scale = noise_scale[idx]
        if basis is not None:
            basis = (basis[0][idx], basis[1])
    extra = basis[0] @ basis[1] @ basis[0].T if basis is not None else None
    lb = np.log([b[0] for b in bounds])
    ub = np.log([b[1] for b in bounds])
    scale = max(float(np.var(r)), 1e-2)
    thetas = [np.clip(h.log(), lb, ub) for h in (start, *starts)]
    for _ in range(restarts):
        # random restarts around the data's own scale
        thetas.append(np.clip(np.log([scale, 0.3, 0.25 * scale]) + rng.normal(0, 1.0, 3), lb, ub))

    r2 = sqdist(X, X)

    def objective(theta: Array) -> tuple[float, Array]:
        lml, g = log_marginal_likelihood(kind, r2, r, theta, extra=extra, noise_scale=noise_scale)
        if hyper_prior is not None:
            lp, lg = hyper_prior.log_density(theta)
            lml, g = lml + lp, g + lg
        return -lml, -g

    if screen and len(thetas) > 1:
        thetas = [min(thetas, key=lambda t: objective(t)[0])]
    best_theta, best_val = thetas[0], np.inf
    for t0 in thetas:
        res = minimize(objective, t0, jac=True, method="L-BFGS-B", bounds=list(zip(lb, ub, strict=True)),
                       options={"maxiter": 100, "ftol": 1e-7, "gtol": 1e-4})
        if res.fun < best_val:
            best_theta, best_val = res.x, res.fun
    return Hyper.from_log(best_theta)


def _chol_append(L: Array, k_new: Array, k_self: float) -> Array:
    """Extend ``L`` (M x M) by one row for a new input: O(M^2) triangular solve."""
    M = len(L)
    out = np.zeros((M + 1, M + 1))
    out[:M, :M] = L
    if M:
        row = solve_triangular(L, k_new, lower=True, check_finite=False)
        out[M, :M] = row
        d = k_self - row @ row
    else:
        d = k_self
    out[M, M] = np.sqrt(max(d, JITTER))
    return out


def _chol_delete(L: Array, k: int) -> Array:
    """Cholesky factor with row/column ``k`` removed: a rank-one update of the trailing block."""
    M = len(L)
    keep = np.r_[0:k, k + 1 : M]
    out = L[np.ix_(keep, keep)].copy()
    x = L[k + 1 :, k].copy()
    T = out[k:, k:]  # view: updated in place (Golub & Van Loan, rank-1 Cholesky update)
    for i in range(len(x)):
        r = np.hypot(T[i, i], x[i])
        c, s = r / T[i, i], x[i] / T[i, i]
        T[i, i] = r
        if i + 1 < len(x):
            T[i + 1 :, i] = (T[i + 1 :, i] + s * x[i + 1 :]) / c
            x[i + 1 :] = c * x[i + 1 :] - s * T[i + 1 :, i]
    return out


class GaussianProcess:
    """An RSSI map: samples, prior mean, hyperparameters and the Cholesky factor.

    State is small (``X``, ``y``, mean parameters, 3 hyperparameters) and fully determines the
    posterior, so it checkpoints as :meth:`state` / :meth:`from_state`.
    """

    def __init__(self, kernel_name: KernelName = "rbf", mean: MeanName = "path_loss",
                 max_samples: int = 300, hyper: Hyper | None = None) -> None:
        if kernel_name not in get_args(KernelName):
            raise EstimationError(f"kernel: expected one of {get_args(KernelName)}, got {kernel_name!r}")
        self.kernel_name: KernelName = kernel_name
        self.mean_kind: MeanName = mean
        self.max_samples = max_samples
        self.hyper = hyper or Hyper()
        self.X = np.zeros((0, 2))
        self.y = np.zeros(0)
        self.mean_fn = MeanFunction("constant", (0.0,))
        self._L = np.zeros((0, 0))
        self._alpha = np.zeros(0)
        self.evicted = 0

    # ------------------------------------------------------------------ data and factor
    @property
    def n(self) -> int:
        return len(self.y)

    def _k(self, A: Array, B: Array) -> Array:
        return kernel(self.kernel_name, A, B, self.hyper.signal_var, self.hyper.length)

    def _resid(self) -> Array:
        return self.y - self.mean_fn(self.X)

    def _refactor(self) -> None:
        K = self._k(self.X, self.X)
        K[np.diag_indices(self.n)] += self.hyper.noise_var + JITTER
        self._L = np.linalg.cholesky(K).astype(np.float64, copy=False)
        self._alpha = cho_solve((self._L, True), self._resid())

    def set_data(self, X: Array, y: Array) -> None:
        X = np.asarray(X, dtype=float).reshape(-1, 2)
        y = np.asarray(y, dtype=float).reshape(-1)
        if len(X) != len(y):
            raise EstimationError(f"set_data: expected as many targets as inputs ({len(X)}), got {len(y)}")
        if not (np.isfinite(X).all() and np.isfinite(y).all()):
            raise EstimationError("set_data: expected finite inputs and targets, got NaN or inf")
        self.X, self.y = X[-self.max_samples :].copy(), y[-self.max_samples :].copy()
        self._refactor()

    def fit(self, X: Array | None = None, y: Array | None = None, *, optimize: bool = True,
            rng: np.random.Generator | None = None, restarts: int = 1) -> GaussianProcess:
        """Fit the mean and (optionally) the hyperparameters, then factorize."""
        if X is not None and y is not None:
            X = np.asarray(X, dtype=float).reshape(-1, 2)[-self.max_samples :]
            y = np.asarray(y, dtype=float).reshape(-1)[-self.max_samples :]
            self.X, self.y = X.copy(), y.copy()
        if self.n < 2:
            raise EstimationError(f"fit: expected >= 2 samples, got {self.n}; add samples first")
        mean_fn, hyper = fit_model(self.kernel_name, self.mean_kind, self.X, self.y, self.hyper,
                                   self.mean_fn, rng if rng is not None else np.random.default_rng(0),
                                   restarts, optimize)
        self.apply(mean_fn, hyper)
        return self

    def apply(self, mean_fn: MeanFunction, hyper: Hyper) -> None:
        """Swap in a mean and hyperparameters (e.g. from a background fit) and refactorize."""
        self.mean_fn, self.hyper = mean_fn, hyper
        if self.n:
            self._refactor()

    def add(self, x: Array, y: float) -> None:
        """Add one sample in O(M^2) with fixed hyperparameters (evicting one when full)."""
        x = np.asarray(x, dtype=float).reshape(2)
        if not (np.isfinite(x).all() and np.isfinite(y)):
            raise EstimationError(f"add: expected a finite sample, got x={x}, y={y}")
        if self.n >= self.max_samples:
            self._evict(x)
        k_new = self._k(self.X, x[None, :])[:, 0]
        k_self = self.hyper.signal_var + self.hyper.noise_var + JITTER
        self._L = _chol_append(self._L, k_new, k_self)
        self.X = np.vstack([self.X, x])
        self.y = np.append(self.y, float(y))
        self._alpha = cho_solve((self._L, True), self._resid())

    def _evict(self, x_new: Array) -> None:
        P = np.vstack([self.X, x_new])
        d2 = sqdist(P, P)
        d2[np.diag_indices(len(P))] = np.inf
        i, j = np.unravel_index(np.argmin(d2), d2.shape)
        victim = int(min(i, j))  # the older of the closest pair; the new sample is the last row
        self._L = _chol_delete(self._L, victim)
        self.X = np.delete(self.X, victim, axis=0)
        self.y = np.delete(self.y, victim)
        self.evicted += 1

    # ------------------------------------------------------------------ posterior
    def _require(self) -> None:
        if self.n == 0:
            raise EstimationError("posterior: expected a fitted GP, got no samples; add samples first")

    def mean_at(self, P: Array) -> Array:
        """Posterior mean (Eq. 2) at ``P`` of shape ``(n, 2)``."""
        self._require()
        return self.mean_fn(P) + self._k(P, self.X) @ self._alpha

    def var_at(self, P: Array) -> Array:
        """Posterior variance of the latent field (Eq. 3) at ``P``; noise excluded."""
        self._require()
        Ks = self._k(self.X, P)
        v = solve_triangular(self._L, Ks, lower=True, check_finite=False)
        return np.maximum(self.hyper.signal_var - (v * v).sum(0), 0.0)

    def grad_mean(self, P: Array) -> Array:
        """Gradient of the posterior mean w.r.t. position, shape ``(n, 2)``."""
        self._require()
        G = kernel_grad_x(self.kernel_name, P, self.X, self.hyper.signal_var, self.hyper.length)
        return self.mean_fn.grad(P) + np.einsum("nmd,m->nd", G, self._alpha)

    def mean_grid(self, xs: Array, ys: Array) -> Array:
        """Posterior mean on the grid ``xs x ys``, shape ``(len(ys), len(xs))``.

        RBF is a product of 1-D factors, so ``sum_m a_m k(x, x_m) k(y, y_m)`` on a grid is
        ``(K_y * a) @ K_x^T`` with ``K_x`` of shape ``(nx, M)``: exact, one matmul. Matérn is
        evaluated on all grid points in one vectorized call.
        """
        self._require()
        if self.kernel_name == "rbf":
            Kx = rbf_factor(xs, self.X[:, 0], self.hyper.length)
            Ky = rbf_factor(ys, self.X[:, 1], self.hyper.length)
            field = (Ky * (self.hyper.signal_var * self._alpha)) @ Kx.T
        else:
            gx, gy = np.meshgrid(xs, ys)
            P = np.column_stack([gx.ravel(), gy.ravel()])
            r2 = sqdist(P, self.X)
            field = (kernel_from_sqdist(self.kernel_name, r2, self.hyper.signal_var,
                                        self.hyper.length) @ self._alpha).reshape(len(ys), len(xs))
        return field + self.mean_fn.grid(xs, ys)

    def log_marginal_likelihood(self) -> float:
        self._require()
        return log_marginal_likelihood(self.kernel_name, sqdist(self.X, self.X), self._resid(),
                                       self.hyper.log(),
                                       with_grad=False)[0]

    # ------------------------------------------------------------------ checkpoint
    def state(self) -> dict[str, object]:
        return {"kernel": self.kernel_name, "mean": self.mean_kind, "max_samples": self.max_samples,
                "hyper": [self.hyper.signal_var, self.hyper.length, self.hyper.noise_var],
                "mean_fn": [self.mean_fn.kind, list(self.mean_fn.params)],
                "X": self.X.tolist(), "y": self.y.tolist()}

    @staticmethod
    def from_state(state: dict) -> GaussianProcess:
        gp = GaussianProcess(state["kernel"], state["mean"], state["max_samples"], Hyper(*state["hyper"]))
        gp.mean_fn = MeanFunction(state["mean_fn"][0], tuple(state["mean_fn"][1]))
        if state["X"]:
            gp.set_data(np.array(state["X"]), np.array(state["y"]))
        return gp

    def copy_with(self, **kw: float) -> Hyper:
        return replace(self.hyper, **kw)


def fit_model(kind: KernelName, mean_kind: MeanName, X: Array, y: Array, start: Hyper,
              previous_mean: MeanFunction | None, rng: np.random.Generator, restarts: int = 1,
              optimize: bool = True, max_fit_samples: int | None = None) -> tuple[MeanFunction, Hyper]:
    """The full (re)fit as a pure function of a data snapshot: mean first, then the kernel on
    the residuals. Safe to run in a worker thread; apply the result with :meth:`GaussianProcess.apply`."""
    mean_fn = fit_mean(mean_kind, X, y, previous=previous_mean)
    hyper = (fit_hyperparameters(kind, X, y - mean_fn(X), start, rng, restarts, max_fit_samples)
             if optimize else start)
    return mean_fn, hyper
