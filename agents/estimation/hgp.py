"""Source search on a GP posterior mean: hierarchical grid search (HGP, paper Sec. IV-B, Eqs. 7-9)
and the paper's baselines (dense grid, sparse grid, gradient ascent).

HGP: level 1 is an ``n x n`` grid of spacing ``r_1`` centred on the given position (the robot's);
level ``k+1`` is centred on level ``k``'s argmax with a half-window of
``max(sigma_k, (n - 1) r_{k+1} / 2)``, where ``sigma_k`` is the positional uncertainty of the
argmax (below), capped at level ``k``'s own half-window. Each level is one vectorized evaluation
of the posterior mean (Kronecker for RBF, see :meth:`GaussianProcess.mean_grid`).

Positional uncertainty (our reading of Eq. 9, in metres rather than dB): the GP posterior std
``s`` at the argmax says how far the mean may be wrong; the argmax is uncertain over the
region where the mean is within ``s`` of its peak. With the local Hessian ``H`` of the mean
(3 x 3 stencil on the level's grid) that radius is ``sqrt(2 s / |lambda_max(H)|)``, floored at
the grid's quantization (``r / sqrt(12)``). Its square is the reported variance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from agents.estimation.gp import GaussianProcess

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LevelTrace:
    """One HGP level, for visualisation: grid centre, half-window (m), argmax and its value."""

    center: tuple[float, float]
    half_window: float
    argmax: tuple[float, float]
    value: float


@dataclass(frozen=True)
class SourceEstimate:
    """A source position estimate with its positional variance (m^2) and search trace."""

    position: tuple[float, float]
    var: float
    value: float
    evaluations: int
    levels: tuple[LevelTrace, ...] = ()


def _axes(center: Array, half: float, n: int) -> tuple[Array, Array]:
    return (np.linspace(center[0] - half, center[0] + half, n),
            np.linspace(center[1] - half, center[1] + half, n))


def _argmax2(mu: Array) -> tuple[int, int]:
    """Row and column of a grid's maximum."""
    iy, ix = np.unravel_index(int(np.argmax(mu)), mu.shape)
    return int(iy), int(ix)


def _positional_sigma(mu: Array, iy: int, ix: int, h: float, post_std: float,
                      fallback: float) -> float:
    """Radius (m) around a grid argmax where the mean stays within ``post_std`` of the peak."""
    n_y, n_x = mu.shape
    if not (0 < iy < n_y - 1 and 0 < ix < n_x - 1):
        return fallback  # argmax on the border: the peak may lie outside this window
    c = mu[iy, ix]
    hxx = (mu[iy, ix + 1] - 2 * c + mu[iy, ix - 1]) / h**2
    hyy = (mu[iy + 1, ix] - 2 * c + mu[iy - 1, ix]) / h**2
    hxy = (mu[iy + 1, ix + 1] - mu[iy + 1, ix - 1] - mu[iy - 1, ix + 1] + mu[iy - 1, ix - 1]) / (4 * h**2)
    lam = np.linalg.eigvalsh(np.array([[hxx, hxy], [hxy, hyy]]))
    flattest = -lam[-1]  # curvature along the flattest direction (positive at a peak)
    if flattest <= 1e-12:
        return fallback
    return float(min(np.sqrt(2.0 * max(post_std, 1e-6) / flattest), fallback))


def hgp_search(gp: GaussianProcess, center: Array | tuple[float, float],
               resolutions: list[float] | tuple[float, ...], n: int = 30) -> SourceEstimate:
    """Hierarchical coarse-to-fine argmax of the posterior mean (Eqs. 7-8) with Eq. 9's variance."""
    c = np.asarray(center, dtype=float).copy()
    half = (n - 1) * resolutions[0] / 2.0
    traces: list[LevelTrace] = []
    sigma = half
    value = -np.inf
    for k, r in enumerate(resolutions):
        if k > 0:
            half = max(min(sigma, half), (n - 1) * r / 2.0)
        xs, ys = _axes(c, half, n)
        mu = gp.mean_grid(xs, ys)
        iy, ix = _argmax2(mu)
        arg = np.array([xs[ix], ys[iy]])
        value = float(mu[iy, ix])
        h = xs[1] - xs[0]
        post_std = float(np.sqrt(gp.var_at(arg[None, :])[0]))
        sigma = max(_positional_sigma(mu, iy, ix, h, post_std, half), h / np.sqrt(12.0))
        traces.append(LevelTrace((float(c[0]), float(c[1])), float(half),
                                 (float(arg[0]), float(arg[1])), value))
        c = arg
    return SourceEstimate((float(c[0]), float(c[1])), float(sigma**2), value, len(resolutions) * n * n,
                          tuple(traces))


def grid_search(gp: GaussianProcess, center: Array | tuple[float, float], half: float,
                resolution: float) -> SourceEstimate:
    """Single-grid argmax over ``center +/- half`` at ``resolution`` (Dense and Sparse baselines)."""
    c = np.asarray(center, dtype=float)
    n = round(2 * half / resolution) + 1
    xs, ys = _axes(c, half, n)
    mu = gp.mean_grid(xs, ys)
    iy, ix = _argmax2(mu)
    arg = np.array([xs[ix], ys[iy]])
    post_std = float(np.sqrt(gp.var_at(arg[None, :])[0]))
    h = xs[1] - xs[0]
    sigma = max(_positional_sigma(mu, iy, ix, h, post_std, half), h / np.sqrt(12.0))
    return SourceEstimate((float(arg[0]), float(arg[1])), sigma**2, float(mu[iy, ix]), n * n)


def dense_search(gp: GaussianProcess, center: Array | tuple[float, float],
                 resolutions: list[float] | tuple[float, ...], n: int = 30) -> SourceEstimate:
    """The paper's "Dense": the finest resolution over level 1's whole window (233 x 233 at the
    defaults: the paper's 240 x 240 spans n r_1 = 3 m, level 1 spans (n - 1) r_1 = 2.9 m)."""
    half = (n - 1) * resolutions[0] / 2.0
    return grid_search(gp, center, half, resolutions[-1])


def sparse_search(gp: GaussianProcess, center: Array | tuple[float, float],
                  resolutions: list[float] | tuple[float, ...], n: int = 30) -> SourceEstimate:
    """The paper's "Sparse": one grid at the coarsest resolution over level 1's window."""
    half = (n - 1) * resolutions[0] / 2.0
    return grid_search(gp, center, half, resolutions[0])


def gradient_ascent(gp: GaussianProcess, start: Array | tuple[float, float], step: float = 0.05,
                    iters: int = 300, tol: float = 1e-4) -> SourceEstimate:
    """Gradient ascent on the posterior mean from ``start`` with backtracking (the paper's baseline)."""
    x = np.asarray(start, dtype=float).copy()
    f = float(gp.mean_at(x[None, :])[0])
    evals = 1
    for _ in range(iters):
        g = gp.grad_mean(x[None, :])[0]
        gn = float(np.linalg.norm(g))
        if gn < 1e-9:
            break
        t = step
        while t > tol:
            cand = x + t * g / gn
            fc = float(gp.mean_at(cand[None, :])[0])
            evals += 1
            if fc > f:
                x, f = cand, fc
                break
            t *= 0.5
        else:
            break
    var = float(gp.var_at(x[None, :])[0])
    return SourceEstimate((float(x[0]), float(x[1])), var, f, evals)
