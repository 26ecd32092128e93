"""Judging a peer's gossip against its own readings (robust fusion).

Pure and vectorized. Two checks, each built so that honest robots pass them by a wide margin:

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
"""

from __future__ import annotations

import numpy as np

from agents.estimation.ap_posterior import Array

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
    if len(misfits) < MIN_JUDGED:
        return {}
    med = float(np.median(list(misfits.values())))
    limit = max(MISFIT_RATIO * med, med + MISFIT_MARGIN_DB)
    return {r: v for r, v in misfits.items() if v > limit}
