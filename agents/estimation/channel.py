"""Cooperative channel calibration: pooling what each robot's own samples say about ``(d0, eta)``.

Every robot hears one AP through the same kind of radio, so the weights ``beta = (d0, eta)`` of
the log-distance model are shared unknowns, up to a per-robot offset on ``d0`` (radios differ):
``beta_j = beta + (o_j, 0)``, ``o_j ~ N(0, OFFSET_STD^2)``.

Robot ``j`` gossips ``own_beta``: its posterior of ``beta_j`` from its own samples alone, under the
common :data:`~agents.estimation.ap_posterior.BASE_PRIOR` (``c`` marginalised). Dividing the base prior out
gives its evidence in information form, ``Lambda_j = S_j^-1 - B0^-1``,
``eta_j = S_j^-1 m_j - B0^-1 b0``; the offset widens it along ``d0`` (Woodbury, no inversion of a
possibly singular ``Lambda_j``). The product of the peers' evidences and the base prior is the
posterior of the common ``beta``; adding this robot's own offset gives its prior. A robot never
re-broadcasts the fused values, only ``own_beta``: nothing is counted twice.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from agents.estimation.ap_posterior import BASE_PRIOR, Array, Gaussian2

OFFSET_STD = 2.0  # dB: prior std of one radio's d0 offset
E_D0 = np.array([1.0, 0.0])


def evidence(own: Gaussian2, base: Gaussian2 = BASE_PRIOR) -> tuple[Array, Array]:
    """``(Lambda, eta)``: the information a robot's own samples add to ``base`` (clipped PSD)."""
    S_inv = np.linalg.inv(own.cov)
    B_inv = np.linalg.inv(base.cov)
    lam = 0.5 * ((S_inv - B_inv) + (S_inv - B_inv).T)
    vals, vecs = np.linalg.eigh(lam)
    lam = (vecs * np.maximum(vals, 0.0)) @ vecs.T
    eta = S_inv @ own.mean - B_inv @ base.mean
    return lam, eta


def _widen_d0(lam: Array, eta: Array, var: float) -> tuple[Array, Array]:
    """Information form of the evidence after adding ``var`` to its ``d0`` axis (Woodbury)."""
    le = lam @ E_D0
    denom = 1.0 + var * float(E_D0 @ le)
    return lam - var * np.outer(le, le) / denom, eta - var * le * float(E_D0 @ eta) / denom


def fused_prior(peers: Iterable[Gaussian2], base: Gaussian2 = BASE_PRIOR,
                offset_std: float | None = None) -> Gaussian2:
    """This robot's prior of its ``(d0, eta)``: base prior times every peer's widened evidence
    (``offset_std``: the radios' d0 offset std, default :data:`OFFSET_STD`)."""
    offset_std = OFFSET_STD if offset_std is None else offset_std
    info = np.linalg.inv(base.cov)
    vec = info @ base.mean
    for own in peers:
        lam, eta = _widen_d0(*evidence(own, base), offset_std**2)
        info = info + lam
        vec = vec + eta
    cov = np.linalg.inv(info)
    cov = cov + offset_std**2 * np.outer(E_D0, E_D0)  # this robot's own radio offset
    return Gaussian2(np.linalg.solve(info, vec), 0.5 * (cov + cov.T))
