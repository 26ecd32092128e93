"""AP-oriented relative localization (paper Eqs. 10-11) with first-order covariance.

Robot ``i`` knows the AP in its own frame (``a_i``), robot ``j`` tells it the AP in ``j``'s frame
(``a_j``) and its own odometry position ``p_j``. With ``R = R(psi_j - psi_i)`` the rotation from
``j``'s frame to ``i``'s (frame headings in the common reference),

    p_i^j = a_i + R (p_j - a_j)                                            (Eq. 11)

Covariance (first order): ``Sigma = S_i + R S_j R^T + J J^T var_psi`` (``S`` the AP posteriors'
2x2 covariances; the two robots' samples are independent) with
``J = dR/dphi (p_j - a_j)`` and ``var_psi`` the sum of both frames' heading variances. With several
APs, the per-AP estimates are fused by inverse-covariance weighting (their shared heading term is
treated as independent, which makes the fused covariance slightly optimistic). When the per-AP
estimates disagree beyond their covariances (real buildings bend each AP's estimate its own way),
the fused covariance is scaled by the Birge ratio ``chi^2 / dof`` of their spread about the fused
value (never below 1): consistent estimates keep the product, inconsistent ones widen it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swarm.errors import EstimationError

Array = NDArray[np.float64]
CHI2_95_2D = 5.991464547107979  # 95 % quantile of chi-square with 2 degrees of freedom
FUSE_JITTER = 1e-12  # m^2 added to each covariance's diagonal before it is inverted


def mahalanobis2(dx: float, dy: float, xx: float, xy: float, yy: float) -> float:
    """The squared Mahalanobis length of ``(dx, dy)`` under the covariance ``[xx, xy, yy]`` (the
    2x2 inverse by hand: called per estimate and per peer, where numpy's call costs more)."""
    return (yy * dx * dx - 2 * xy * dx * dy + xx * dy * dy) / (xx * yy - xy * xy)


def inside95(dx: float, dy: float, xx: float, xy: float, yy: float) -> bool:
    """Whether the error ``(dx, dy)`` lies in the 95 % ellipse of the covariance ``[xx, xy, yy]``."""
    det = xx * yy - xy * xy
    if not (det > 0 and np.isfinite(det)):
        return False
    return bool(mahalanobis2(dx, dy, xx, xy, yy) <= CHI2_95_2D)


def _mat2(a: Array, b: Array, c: Array, d: Array) -> Array:
    """``[[a, b], [c, d]]`` stacked over the entries' shape (one allocation: a peer's Eq. 11 is
    a few 2x2 products, where nested ``np.stack`` calls cost more than the maths)."""
    out = np.empty((*np.shape(a), 2, 2))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = a, b, c, d
    return out


def rot(phi: float | Array) -> Array:
    """R(phi), shape ``phi.shape + (2, 2)``."""
    c, s = np.cos(phi), np.sin(phi)
    return _mat2(c, -s, s, c)


def drot(phi: float | Array) -> Array:
    """dR/dphi, shape ``phi.shape + (2, 2)``."""
    c, s = np.cos(phi), np.sin(phi)
    return _mat2(-s, -c, c, -s)

Cov2 = Array | tuple[tuple[float, float], tuple[float, float]]  # a 2x2 covariance, array or nested tuple

@dataclass(frozen=True)
class FrameView:
    """What one robot knows of itself: AP estimates (own frame, var in m^2), pose, frame heading."""

    ap: dict[str, tuple[tuple[float, float], Cov2]]  # ap id -> ((x, y), 2x2 covariance, m^2)
    position: tuple[float, float]
    frame_heading: float
    heading_var: float = 0.0


@dataclass(frozen=True)
class RelativeFix:
    position: tuple[float, float]
    cov: tuple[tuple[float, float], tuple[float, float]]
    aps_used: tuple[str, ...]
    # every number finite: checked once, when the fix is made (an agent reads it for every peer
    # every tick, and reuses a fix for many ticks)
    finite: bool = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        (x, y), ((a, b), (c, d)) = self.position, self.cov
        fin = math.isfinite  # unrolled: an agent makes a few fixes every tick
        object.__setattr__(self, "finite", fin(x) and fin(y) and fin(a) and fin(b) and fin(c) and fin(d))


def _cov2(S: Array | float, shape: tuple[int, ...]) -> Array:
    S = np.asarray(S, float)
    return np.broadcast_to(S * np.eye(2) if S.ndim == 0 else S, (*shape, 2, 2))


def relative_position(a_i: Array, S_i: Array | float, a_j: Array, S_j: Array | float, p_j: Array,
                      psi_i: float, psi_j: float | Array, heading_var: float | Array = 0.0) -> tuple[Array, Array]:
    """Eq. 11 for one AP; returns ``(p_i^j, Sigma)``, Sigma of shape (..., 2, 2).

    Vectorized over peers: ``a_j``, ``p_j`` of shape (K, 2), ``S_j`` (K, 2, 2), ``psi_j`` and
    ``heading_var`` (K,) give K estimates at once. ``S_i``, ``S_j``: the AP covariances (2x2, or a
    scalar per-axis variance)."""
    v = np.asarray(p_j, float) - np.asarray(a_j, float)
    phi = np.asarray(psi_j, float) - psi_i
    lead = v.shape[:-1]
    phi = np.broadcast_to(phi, lead)
    R, dR = rot(phi), drot(phi)
    p = np.asarray(a_i, float) + np.einsum("...ij,...j->...i", R, v)
    J = np.einsum("...ij,...j->...i", dR, v)
    hv = np.broadcast_to(np.asarray(heading_var, float), lead)
    cov = (_cov2(S_i, lead) + R @ _cov2(S_j, lead) @ np.swapaxes(R, -1, -2)
           + hv[..., None, None] * (J[..., :, None] * J[..., None, :]))
    return p, 0.5 * (cov + np.swapaxes(cov, -1, -2))


def fuse(estimates: list[tuple[Array, Array]]) -> tuple[Array, Array]:
    """Inverse-covariance weighted fusion of ``[(p, Sigma), ...]`` (each may carry a leading peer axis)."""
    if not estimates:
        raise EstimationError("fuse: expected at least one estimate, got none")
    if len(estimates) == 1:
        return estimates[0]
    infos = [np.linalg.inv(S + FUSE_JITTER * np.eye(2)) for _, S in estimates]
    info = sum(infos)
    vec = sum(np.einsum("...ij,...j->...i", Si, p) for Si, (p, _) in zip(infos, estimates, strict=True))
    P = np.linalg.inv(info)
    p = np.einsum("...ij,...j->...i", P, vec)
    P = P * birge_ratio(p, infos, estimates)[..., None, None]
    return p, 0.5 * (P + np.swapaxes(P, -1, -2))


def birge_ratio(p: Array, infos: list[NDArray[np.floating[Any]]], estimates: list[tuple[Array, Array]]) -> Array:
    """``max(1, chi^2 / dof)`` of the estimates about their fused value ``p`` (``dof = 2 (n - 1)``)."""
    chi2 = sum(np.einsum("...i,...ij,...j->...", q - p, Si, q - p)
               for Si, (q, _) in zip(infos, estimates, strict=True))
    return np.maximum(1.0, np.asarray(chi2) / (2 * (len(estimates) - 1)))


def locate_neighbors(me: FrameView, peers: dict[str, FrameView]) -> dict[str, RelativeFix]:
    """Every peer's position in my frame from every AP we both estimate; peers sharing no AP are
    left out. Plain floats, peer by peer: an agent computes a few new peers a tick, where numpy's
    per-call cost is most of the work (:func:`relative_position` and :func:`fuse` are the same
    maths over arrays, and the tests hold the two together)."""
    out: dict[str, RelativeFix] = {}
    mine = {ap: (float(a[0]), float(a[1]), *_upper(S)) for ap, (a, S) in me.ap.items()}
    for rid, peer in peers.items():
        common = tuple(sorted(mine.keys() & peer.ap.keys()))
        if not common:
            continue
        phi = peer.frame_heading - me.frame_heading
        c, s = math.cos(phi), math.sin(phi)
        hv = me.heading_var + peer.heading_var
        px, py = peer.position
        ests = [_eq11(mine[ap], peer.ap[ap], px, py, c, s, hv) for ap in common]
        x, y, xx, xy, yy = ests[0] if len(ests) == 1 else _fuse(ests)
        out[rid] = RelativeFix((x, y), ((xx, xy), (xy, yy)), common)
    return out


Est2 = tuple[float, float, float, float, float]  # x, y and the covariance's upper triangle


def _upper(S: Cov2) -> tuple[float, float, float]:
    return float(S[0][0]), float(S[0][1]), float(S[1][1])


def _eq11(mine: Est2, theirs: tuple[tuple[float, float], Cov2], px: float, py: float,
          c: float, s: float, hv: float) -> Est2:
    """:func:`relative_position` for one peer and one AP; ``(c, s)`` = cos, sin of the frames'
    heading difference."""
    ax, ay, sxx, sxy, syy = mine
    (bx, by), T = theirs
    txx, txy, tyy = _upper(T)
    vx, vy = px - bx, py - by
    jx, jy = -s * vx - c * vy, c * vx - s * vy  # dR/dphi v
    u, w = c * txx - s * txy, c * txy - s * tyy  # first row of R T
    g, h = s * txx + c * txy, s * txy + c * tyy  # second row of R T
    rxy = 0.5 * ((u * s + w * c) + (g * c - h * s))  # R T R^T, symmetrized as relative_position does
    return (ax + c * vx - s * vy, ay + s * vx + c * vy, sxx + (u * c - w * s) + hv * jx * jx,
            sxy + rxy + hv * jx * jy, syy + (g * s + h * c) + hv * jy * jy)


def _fuse(ests: list[Est2]) -> Est2:
    """:func:`fuse` (inverse-covariance weights, the Birge ratio) of one peer's per-AP estimates."""
    infos = []
    Ixx = Ixy = Iyy = vx = vy = 0.0
    for x, y, xx, xy, yy in ests:
        xx, yy = xx + FUSE_JITTER, yy + FUSE_JITTER
        det = xx * yy - xy * xy
        a, b, d = yy / det, -xy / det, xx / det
        infos.append((a, b, d, x, y))
        Ixx, Ixy, Iyy = Ixx + a, Ixy + b, Iyy + d
        vx, vy = vx + a * x + b * y, vy + b * x + d * y
    det = Ixx * Iyy - Ixy * Ixy
    Pxx, Pxy, Pyy = Iyy / det, -Ixy / det, Ixx / det
    px, py = Pxx * vx + Pxy * vy, Pxy * vx + Pyy * vy
    chi2 = sum(a * (x - px) ** 2 + 2.0 * b * (x - px) * (y - py) + d * (y - py) ** 2 for a, b, d, x, y in infos)
    k = max(1.0, chi2 / (2 * (len(ests) - 1)))
    return px, py, Pxx * k, Pxy * k, Pyy * k


def locate_neighbor(me: FrameView, peer: FrameView) -> RelativeFix | None:
    """The peer's position in my frame from every AP we both estimate; None if we share none."""
    return locate_neighbors(me, {"peer": peer}).get("peer")
