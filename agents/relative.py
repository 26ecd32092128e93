"""AP-oriented relative localization (paper Eqs. 10-11) with first-order covariance.

Robot ``i`` knows the AP in its own frame (``a_i``), robot ``j`` tells it the AP in ``j``'s frame
(``a_j``) and its own odometry position ``p_j``. With ``R = R(psi_j - psi_i)`` the rotation from
``j``'s frame to ``i``'s (frame headings in the common reference),

    p_i^j = a_i + R (p_j - a_j)                                            (Eq. 11)

Covariance (first order): ``Sigma = S_i + R S_j R^T + J J^T var_psi`` (``S`` the AP posteriors'
2x2 covariances; the two robots' samples are independent) with
``J = dR/dphi (p_j - a_j)`` and ``var_psi`` the sum of both frames' heading variances. With several
APs, the per-AP estimates are fused by inverse-covariance weighting (their shared heading term is
treated as independent, which makes the fused covariance slightly optimistic).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from swarm.errors import EstimationError

Array = NDArray[np.float64]


def rot(phi: float) -> Array:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def drot(phi: float) -> Array:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[-s, -c], [c, -s]])


@dataclass(frozen=True)
class FrameView:
    """What one robot knows of itself: AP estimates (own frame, var in m^2), pose, frame heading."""

    ap: dict[str, tuple[tuple[float, float], Array]]  # ap id -> ((x, y), 2x2 covariance, m^2)
    position: tuple[float, float]
    frame_heading: float
    heading_var: float = 0.0


@dataclass(frozen=True)
class RelativeFix:
    position: tuple[float, float]
    cov: tuple[tuple[float, float], tuple[float, float]]
    aps_used: tuple[str, ...]


def relative_position(a_i: Array, S_i: Array | float, a_j: Array, S_j: Array | float, p_j: Array,
                      psi_i: float, psi_j: float, heading_var: float = 0.0) -> tuple[Array, Array]:
    """Eq. 11 for one AP; returns ``(p_i^j, Sigma)`` with ``Sigma`` of shape (2, 2).

    ``S_i``, ``S_j``: the AP covariances (2x2, or a scalar per-axis variance)."""
    phi = psi_j - psi_i
    v = np.asarray(p_j, float) - np.asarray(a_j, float)
    R = rot(phi)
    p = np.asarray(a_i, float) + R @ v
    J = drot(phi) @ v
    S_i = S_i * np.eye(2) if np.isscalar(S_i) else np.asarray(S_i, float)
    S_j = S_j * np.eye(2) if np.isscalar(S_j) else np.asarray(S_j, float)
    cov = S_i + R @ S_j @ R.T + heading_var * np.outer(J, J)
    return p, 0.5 * (cov + cov.T)


def fuse(estimates: list[tuple[Array, Array]]) -> tuple[Array, Array]:
    """Inverse-covariance weighted fusion of ``[(p, Sigma), ...]``."""
    if not estimates:
        raise EstimationError("fuse: expected at least one estimate, got none")
    if len(estimates) == 1:
        return estimates[0]
    info = np.zeros((2, 2))
    vec = np.zeros(2)
    for p, S in estimates:
        Si = np.linalg.inv(S + 1e-12 * np.eye(2))
        info += Si
        vec += Si @ p
    P = np.linalg.inv(info)
    return P @ vec, 0.5 * (P + P.T)


def locate_neighbor(me: FrameView, peer: FrameView) -> RelativeFix | None:
    """The peer's position in my frame from every AP we both estimate; None if we share none."""
    common = sorted(set(me.ap) & set(peer.ap))
    if not common:
        return None
    per_ap = []
    for ap in common:
        a_i, S_i = me.ap[ap]
        a_j, S_j = peer.ap[ap]
        per_ap.append(relative_position(np.array(a_i), S_i, np.array(a_j), S_j,
                                        np.array(peer.position), me.frame_heading,
                                        peer.frame_heading, me.heading_var + peer.heading_var))
    p, S = fuse(per_ap)
    return RelativeFix((float(p[0]), float(p[1])),
                       ((float(S[0, 0]), float(S[0, 1])), (float(S[1, 0]), float(S[1, 1]))),
                       tuple(common))
