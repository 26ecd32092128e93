"""Judging a peer's gossip against the robot's own data and the other peers (robust fusion).

Pure and vectorized. Two checks, each built so that honest robots pass them by a wide margin:

* **channel summaries** (:func:`screen_channels`): a peer's ``(d0, eta)`` evidence must agree with
  what every other source (this robot's own evidence and the other peers', fused as the prior is,
  :func:`agents.estimation.channel.fused_prior`) says, within their covariances plus
  :data:`CHANNEL_FLOOR` (radios differ by a d0 offset, :data:`agents.estimation.channel.OFFSET_STD`,
  and a fit's covariance ignores model discrepancy). The worst outlier is removed and the rest
  judged again, so one liar cannot drag the consensus onto an honest peer.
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

from agents.estimation.ap_posterior import Array, Gaussian2
from agents.estimation.channel import fused_prior

CHI2_2_999 = 13.816  # 99.9 % quantile of chi-square with 2 degrees of freedom
# covariance added to every channel comparison: (3 dB)^2 on d0 (two radios' offsets, 2 dB each,
# plus slack), (0.3)^2 on eta (the base prior's std: a fit's eta is the least certain part)
CHANNEL_FLOOR = np.diag([3.0**2, 0.3**2])
REST_MAX_D0_VAR = 4.0**2  # dB^2: the others must know d0 this well to judge a summary
UNJUDGED_INFLATE = 4.0  # an unjudged summary's covariance is taken this many times wider
CLAIM_MAX_VAR = 0.5**2  # m^2 per axis: only a confident AP claim is judged against its own map
MIN_DISTANCE_M = 0.1  # the log-distance law is clipped here (as the estimator's mean)
MIN_MAP_READINGS = 20  # a map with fewer readings of an AP is not judged
MISFIT_RATIO = 2.0  # a peer's misfit above twice the median robot's ...
MISFIT_MARGIN_DB = 3.0  # ... and more than this above it is an outlier
# a summary's d0 more than LEVEL_MARGIN_DB + LEVEL_SIGMAS std from its own map's level is a lie
# (honest robots: within 9 dB in the simulated scenarios, most within 1-2 dB; a 20 dB lie: 19-21)
LEVEL_MARGIN_DB = 10.0
LEVEL_SIGMAS = 3.0
MIN_JUDGED = 3  # robots whose maps are judged together, at least (a median needs a majority)


def _disagreement(one: Gaussian2, rest: Gaussian2) -> float:
    d = one.mean - rest.mean
    return float(d @ np.linalg.solve(one.cov + rest.cov + CHANNEL_FLOOR, d))


def screen_channels(own: Gaussian2 | None, peers: dict[str, Gaussian2],
                    limit: float = CHI2_2_999) -> tuple[dict[str, Gaussian2], dict[str, float]]:
    """The peers whose summaries agree with the rest (to fuse), and the rejected ones with their
    squared Mahalanobis distance (chi-square, 2 dof) to the consensus of the others. A summary the
    others cannot judge yet (their d0 vaguer than :data:`REST_MAX_D0_VAR`) is kept with its
    covariance times :data:`UNJUDGED_INFLATE`: a lone liar moves the prior a quarter as much."""
    kept, rejected = dict(peers), {}
    while kept:
        worst, worst_d2 = None, limit
        for rid, g in kept.items():
            others = [h for r, h in kept.items() if r != rid] + ([own] if own is not None else [])
            d2 = _disagreement(g, fused_prior(others)) if others else 0.0
            if d2 > worst_d2:
                worst, worst_d2 = rid, d2
        if worst is None:
            break
        rejected[worst] = worst_d2
        del kept[worst]
    out = {}
    for rid in sorted(kept):
        g = kept[rid]
        judged = _informative([h for r, h in kept.items() if r != rid] + ([own] if own is not None else []))
        out[rid] = g if judged else Gaussian2(g.mean, g.cov * UNJUDGED_INFLATE)
    return out, rejected


def _informative(sources: list[Gaussian2]) -> bool:
    return bool(sources) and float(fused_prior(sources).cov[0, 0]) <= REST_MAX_D0_VAR


def _levels(P: Array, m: Array, n: Array, ap: Array, eta: float) -> tuple[Array, Array] | None:
    """Per cell ``m + 10 eta log10 d`` (= d0 + residual) and its weight; None below
    :data:`MIN_MAP_READINGS` readings. ``P`` (K, 2) cells, ``m`` (K,) mean RSSI (NaN: not heard),
    ``n`` (K,) readings."""
    ok = np.isfinite(m) & (n > 0)
    if n[ok].sum() < MIN_MAP_READINGS:
        return None
    d = np.maximum(np.linalg.norm(P[ok] - ap, axis=1), MIN_DISTANCE_M)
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
