"""Stationary covariance functions on 2-D inputs with gradients in log-hyperparameters.

Hyperparameters are ``theta = log([signal_var, length_scale])``; the GP adds ``noise_var``.
RBF is Eq. 1 of the paper, ``k(x, x') = s^2 exp(-|x - x'|^2 / (2 l^2))``; Matérn 5/2 is
Rasmussen & Williams (2006), Eq. 4.17. Both are functions of distance only, and RBF is also a
product of 1-D factors, which :func:`rbf_factor` exposes for the Kronecker grid evaluation.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from numpy.typing import NDArray

KernelName = Literal["rbf", "matern12", "matern52"]
Array = NDArray[np.float64]
SQRT5 = np.sqrt(5.0)


def sqdist(A: Array, B: Array) -> Array:
    """Pairwise squared distances, shape ``(len(A), len(B))``, clipped at 0."""
    dx = A[:, 0, None] - B[None, :, 0]
    dy = A[:, 1, None] - B[None, :, 1]
    return dx * dx + dy * dy


def kernel_from_sqdist(name: KernelName, r2: Array, signal_var: float, length: float) -> Array:
    """Covariance from squared distances."""
    if name == "rbf":
        return signal_var * np.exp(-0.5 * r2 / length**2)
    if name == "matern12":
        return signal_var * np.exp(-np.sqrt(np.maximum(r2, 0.0)) / length)
    s = SQRT5 * np.sqrt(np.maximum(r2, 0.0)) / length
    return signal_var * (1.0 + s + s * s / 3.0) * np.exp(-s)


def kernel(name: KernelName, A: Array, B: Array, signal_var: float, length: float) -> Array:
    """Cross-covariance ``K(A, B)``, shape ``(len(A), len(B))``."""
    return kernel_from_sqdist(name, sqdist(A, B), signal_var, length)


def kernel_and_grads(
    name: KernelName, r2: Array, signal_var: float, length: float
) -> tuple[Array, Array, Array]:
    """``K`` and its derivatives w.r.t. ``log signal_var`` and ``log length``.

    For RBF, dK/dlog(l) = K * r^2 / l^2. For Matérn 5/2 with s = sqrt(5) r / l,
    dK/dlog(l) = s2 * s^2 (1 + s) / 3 * exp(-s).
    """
    K = kernel_from_sqdist(name, r2, signal_var, length)
    if name == "rbf":
        dl = K * (r2 / length**2)
    elif name == "matern12":
        dl = K * (np.sqrt(np.maximum(r2, 0.0)) / length)
    else:
        s = SQRT5 * np.sqrt(np.maximum(r2, 0.0)) / length
        dl = signal_var * s * s * (1.0 + s) / 3.0 * np.exp(-s)
    return K, K, dl  # dK/dlog(s2) = K: the caller adds noise to a copy


def rbf_factor(coords: Array, centers: Array, length: float) -> Array:
    """1-D RBF factor ``exp(-(c_i - x_m)^2 / (2 l^2))``, shape ``(len(coords), len(centers))``."""
    d = coords[:, None] - centers[None, :]
    return np.exp(-0.5 * (d * d) / length**2)


def kernel_grad_x(name: KernelName, P: Array, X: Array, signal_var: float, length: float) -> Array:
    """Gradient of ``k(p, x_m)`` w.r.t. ``p``, shape ``(len(P), len(X), 2)``."""
    diff = P[:, None, :] - X[None, :, :]
    r2 = (diff**2).sum(-1)
    if name == "rbf":
        K = signal_var * np.exp(-0.5 * r2 / length**2)
        return -(K / length**2)[..., None] * diff
    r = np.sqrt(np.maximum(r2, 0.0))
    if name == "matern12":
        # dk/dr = -k / l; dr/dp = diff / r (0 at r = 0, where the kernel has a kink)
        coef = -signal_var * np.exp(-r / length) / (length * np.where(r > 0, r, 1.0))
        return coef[..., None] * diff
    s = SQRT5 * r / length
    # dk/dr = -s2 * (5 r / (3 l^2)) (1 + s) exp(-s); d r/d p = diff / r
    coef = -signal_var * (5.0 / (3.0 * length**2)) * (1.0 + s) * np.exp(-s)
    return coef[..., None] * diff
