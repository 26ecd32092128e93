"""Judging a peer's gossip against its own readings (robust fusion).

Pure and vectorized. Three checks, each built so that honest robots pass them by a wide margin:

* **channel summary against the peer's own map** (:func:`map_level`, :func:`level_contradicts`):
  the d0 a peer gossips must match the level its own map summary implies at its own AP claim (one
  radio, one set of readings: no radio offset between them); a d0 20 dB off is caught from the
  first summary on, before the other peers' summaries are sharp enough to judge it.
* **AP claim against the peer's own map** (:func:`map_misfit`): a peer's map summary (mean RSSI
  per cell, its frame) must be explained by its own AP estimate through the log-distance law about
  as well as every robot's map is by its own estimate; a robot that claims an AP metres from where
  its own readings put it stands out against the median robot (:func:`misfit_outliers`), real
  buildings' misfits included, since every robot suffers them alike; the agent names a peer only
  when most of the APs judged say so (real radio breaks the law near one AP or another).
* **AP claim against its own map's posterior** (:func:`map_posterior`, :func:`claim_chi2`,
  :func:`claim_outliers`): the AP position a peer's map summary implies by itself, as a posterior
  (the law with (d0, eta) integrated out, each cell's spread over the steep near field counted), and
  the claim's chi-square against it, judged against the median robot's. It has power where the
  misfit has none: a liar unsure of its AP (0.5-0.75 m std) hides a 3 m shift inside its misfit,
  not inside its own map's posterior.
"""

from __future__ import annotations

import numpy as np

from agents.estimation.alignment import CELL_M
from agents.estimation.ap_posterior import BASE_PRIOR, Array, Gaussian2, PriorBox
from agents.estimation.relative import Cov2, mahalanobis2

CLAIM_MAX_VAR = 0.5**2  # m^2 per axis: only a confident AP claim is judged against its own map
MIN_DISTANCE_M = 0.1  # the log-distance law is clipped here (as the estimator's mean)
NEAR_FIELD_M = 0.5  # map cells this close to a claimed AP are not judged (one cell of the map)
MIN_MAP_READINGS = 20  # a map with fewer readings of an AP is not judged
MISFIT_RATIO = 2.0  # a peer's misfit above twice the median robot's ...
MISFIT_MARGIN_DB = 3.0  # ... and more than this above it is an outlier
MIN_JUDGED = 3  # robots whose maps are judged together, at least (a median needs a majority)
# a summary's d0 more than LEVEL_MARGIN_DB + LEVEL_SIGMAS std from its own map's level is a lie
# (honest robots: within 9 dB in the simulated scenarios, most within 1-2 dB; a 20 dB lie: 19-21)
LEVEL_MARGIN_DB = 10.0
LEVEL_SIGMAS = 3.0


def _levels(P: Array, m: Array, n: Array, ap: Array, eta: float) -> tuple[Array, Array] | None:
    """Per cell ``m + 10 eta log10 d`` (= d0 + residual) and its weight; None below
    :data:`MIN_MAP_READINGS` readings. ``P`` (K, 2) cells, ``m`` (K,) mean RSSI (NaN: not heard),
    ``n`` (K,) readings."""
    dist = np.linalg.norm(P - ap, axis=1)
    # the cells next to the claimed AP are left out: there the law is least true (near field,
    # antenna pattern) and its log term most sensitive, so an honest robot that drove past its
    # AP would misfit most; a claim metres off keeps the true AP's cells, far from it, in
    ok = np.isfinite(m) & (n > 0) & (dist >= NEAR_FIELD_M)
    if n[ok].sum() < MIN_MAP_READINGS:
        return None
    d = np.maximum(dist[ok], MIN_DISTANCE_M)
    return m[ok] + 10.0 * eta * np.log10(d), n[ok] / n[ok].sum()


def map_misfit(P: Array, m: Array, n: Array, ap: Array, eta: float) -> float | None:
    """Weighted std (dB) of a map's cell means about the log-distance law from ``ap`` with path
    loss exponent ``eta`` (its level fitted: d0 and the radio's offset do not matter); None when
    the map holds too few readings of the AP."""
    if (lv := _levels(P, m, n, ap, eta)) is None:
        return None
    r, w = lv
    return float(np.sqrt(w @ (r - w @ r) ** 2))


def map_level(P: Array, m: Array, n: Array, ap: Array, eta: float) -> float | None:
    """The d0 a map's cell means imply with the AP at ``ap`` and path loss exponent ``eta``."""
    lv = _levels(P, m, n, ap, eta)
    return None if lv is None else float(lv[1] @ lv[0])


def level_contradicts(level: float, d0: float, d0_var: float) -> bool:
    """Whether a peer's channel summary ``d0`` contradicts the level its own map implies at its own
    AP claim (:func:`map_level`): one radio, one set of readings, so no radio offset between them;
    honest peers stay within a few dB (the level is a cruder fit than the posterior's)."""
    return abs(level - d0) > LEVEL_MARGIN_DB + LEVEL_SIGMAS * np.sqrt(d0_var)


def misfit_outliers(misfits: dict[str, float]) -> dict[str, float]:
    """The robots whose misfit stands out against the median robot's (at least 3 judged)."""
    return _outliers(misfits, MISFIT_RATIO, MISFIT_MARGIN_DB, MIN_JUDGED)


def _outliers(values: dict[str, float], ratio: float, margin: float, least: int) -> dict[str, float]:
    """The values above both ``ratio`` times and ``margin`` more than their median (at least
    ``least`` of them: a median needs a majority)."""
    if len(values) < least:
        return {}
    med = float(np.median(list(values.values())))
    limit = max(ratio * med, med + margin)
    return {r: v for r, v in values.items() if v > limit}


# ----------------------------------------------------------------------------- claim vs own map
# The AP posterior a peer's map summary implies by itself. A cell mean is read at the cell's mean
# position, but its readings were spread over the cell, and near the AP the law is steep: the
# spread adds (d mean / d position)^2 x spread to a cell's variance, which grows as 1 / d^2 next to
# the candidate AP (the near field the misfit check leaves out). Without it a map of a few cells
# near its AP claims metres of certainty it does not have (an honest robot of byzantine seed 10 sat
# 2.9 m and 18 chi-square from its own map's posterior).
CLAIM_READ_DB2 = 8.0  # dB^2: one reading about its cell's field (the simulated 2 dB + 2 dB)
CLAIM_DISC_DB2 = 1.0  # dB^2: each cell's own departure from the law
CLAIM_POS_M2 = CELL_M**2 / 12.0  # m^2 per axis: readings uniform over a cell
CLAIM_GRID = 32  # candidate AP positions per axis over the prior box
CLAIM_RATIO = 2.0  # a claim's chi-square above twice the median robot's ...
CLAIM_MARGIN = 4.0  # ... and more than this above it is an outlier
# a map's cells do not err independently (walls and furniture shape the field over metres): its
# log likelihood is tempered to at most this many cells' worth (ble-tracks: an honest robot sat
# 155 chi-square from its own map's untempered posterior, against 0.6-2.4 for the median robot)
CLAIM_CELLS = 8.0
# with 3 robots the median robot is one robot: on the HGP-RL lab recordings one honest robot's
# claim stood out against the other two all run long; a majority of others is needed to judge
CLAIM_MIN_JUDGED = 4
LN10 = float(np.log(10.0))


def map_posterior(P: Array, m: Array, n: Array, box: PriorBox) -> Gaussian2 | None:
    """Mean and covariance of the AP position that a map summary's cell means ``m`` (at cell
    positions ``P``, ``n`` readings each) imply under the log-distance law, (d0, eta) integrated out
    under the base prior (GPML Eq. 2.43: for a fixed AP the weights are linear), on a grid over
    ``box``; None below :data:`MIN_MAP_READINGS` readings."""
    ok = np.isfinite(m) & (n > 0)
    if n[ok].sum() < MIN_MAP_READINGS or ok.sum() < 2:
        return None
    X, y, k = P[ok], m[ok], n[ok]
    center, half = box.bounds()
    xs = np.linspace(center[0] - half[0], center[0] + half[0], CLAIM_GRID)
    ys = np.linspace(center[1] - half[1], center[1] + half[1], CLAIM_GRID)
    C = np.column_stack([a.ravel() for a in np.meshgrid(xs, ys)])
    # squared distances (G^2, K) by one GEMM, as log_distance does
    d2 = np.maximum((C * C).sum(1)[:, None] + (X * X).sum(1)[None, :] - 2.0 * C @ X.T, MIN_DISTANCE_M**2)
    g = -5.0 * np.log10(d2)
    # |grad| = 10 eta / (ln 10 d), along the line to the AP: one axis of the spread counts
    slope2 = (10.0 * float(BASE_PRIOR.mean[1]) / LN10) ** 2 * CLAIM_POS_M2 / d2
    W = 1.0 / (slope2 + (CLAIM_READ_DB2 / k + CLAIM_DISC_DB2))
    Binv = np.linalg.inv(BASE_PRIOR.cov)
    b = BASE_PRIOR.mean
    A = np.empty((len(C), 2, 2))
    A[:, 0, 0] = Binv[0, 0] + W.sum(1)
    A[:, 0, 1] = A[:, 1, 0] = Binv[0, 1] + (W * g).sum(1)
    A[:, 1, 1] = Binv[1, 1] + (W * g * g).sum(1)
    r = Binv @ b + np.column_stack([W @ y, (W * g) @ y])
    beta = np.linalg.solve(A, r[..., None])[..., 0]
    # log N(y; H b, W^-1 + H B H^T) up to a constant (Woodbury and the determinant lemma)
    logp = -0.5 * (W @ (y * y) - (r * beta).sum(1) - np.log(W).sum(1) + np.linalg.slogdet(A)[1])
    logp = logp / max(1.0, len(y) / CLAIM_CELLS) + box.log_density(C)
    w = np.exp(logp - logp.max())
    w /= w.sum()
    mean = w @ C
    e = C - mean
    cov = (w[:, None] * e).T @ e + np.diag([(xs[1] - xs[0]) ** 2, (ys[1] - ys[0]) ** 2]) / 12.0
    return Gaussian2(mean, 0.5 * (cov + cov.T))


def claim_chi2(post: Gaussian2, claim: Array, claim_cov: Cov2 = ((0.0, 0.0), (0.0, 0.0))) -> float:
    """The squared Mahalanobis distance of a claimed AP position from ``post``, under both
    covariances: the claim's own ``claim_cov`` (2x2) counts, since a claim that says it
    does not know agrees with any map (at 50 robots every claim of a 30 s run is box-wide; with
    the claim's covariance left out, honest robots whose maps had passed near the AP sat 5-58
    chi-square from their maps' posteriors and were named)."""
    # plain floats: at 50 robots every peer's claim is judged once a second
    return mahalanobis2(float(claim[0] - post.mean[0]), float(claim[1] - post.mean[1]),
                        float(post.cov[0, 0]) + float(claim_cov[0][0]), float(post.cov[0, 1]) + float(claim_cov[0][1]),
                        float(post.cov[1, 1]) + float(claim_cov[1][1]))


def claim_outliers(chi2: dict[str, float]) -> dict[str, float]:
    """The robots whose claim sits much farther from their own map's posterior than the median
    robot's does (at least :data:`CLAIM_MIN_JUDGED` judged): relative, as the misfit check, since
    real radio puts every honest claim some way from what the law reads off a map."""
    return _outliers(chi2, CLAIM_RATIO, CLAIM_MARGIN, CLAIM_MIN_JUDGED)
