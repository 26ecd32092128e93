"""One robot's AP estimator: a GP per access point, its refit schedule and the HGP search.

Used by the agent process, the benchmarks and ``swarm replay``. Refits are pure jobs on a data
snapshot (:func:`agents.estimation.gp.fit_model`); :class:`RobotEstimator` says when one is due and when its
result must be applied, so a caller can run it in a worker thread and still be deterministic: a
job started at sample ``n`` is applied exactly when sample ``n + lag`` has been added.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, replace
from typing import Literal, TypeVar

import numpy as np
from numpy.typing import NDArray

from agents.estimation.ap_posterior import (
    BASE_PRIOR,
    ApPosterior,
    DenseNoise,
    DistanceRows,
    Gaussian2,
    PriorBox,
    ap_posterior,
    arena_prior,
    log_distance,
    mixture,
)
from agents.estimation.gp import (
    GaussianProcess,
    Hyper,
    HyperPrior,
    LogNormal,
    block_cv_log_score,
    fit_hyperparameters,
    fit_model,
)
from agents.estimation.hgp import SourceEstimate, hgp_search
from agents.estimation.kernels import KernelName, kernel_from_sqdist, sqdist
from agents.estimation.samples import SampleSet
from agents.realtime import (
    FIRST_FIT_MS_ESTIMATE,
    HYPER_STAGGER_STEPS,
    REALTIME_HYPER_GROWTH,
    REALTIME_HYPER_SHARE,
    REALTIME_REFIT_MS_PER_SAMPLE,
    REFIT_NICE,
)
from swarm.messages import sym2
from swarm.scenario import DEFAULT_RESOLUTIONS, AgentConfig, Arena, HyperPriorConfig, LogNormalConfig

Array = NDArray[np.float64]
EstimatorMean = Literal["bayes", "path_loss", "constant"]
# The residual GP of the Bayesian model may be far shorter than a radio map's: a 1 cm shadowing
# cell revisited (a robot turning in place) is one draw, not many.
BAYES_BOUNDS = ((1e-2, 1e4), (0.004, 20.0), (1e-2, 1e3))
BAYES_STARTS = (Hyper(4.0, 0.01, 4.0), Hyper(4.0, 1.0, 4.0))
FIRST_FIT_ROUNDS = 2  # alternations of (AP posterior, hyperparameters) on the first fit
# Model-discrepancy check (delete-one-block jackknife, Efron & Tibshirani Ch. 11): the posterior
# mean is recomputed without each of JACK_BLOCKS consecutive stretches of the path. Where the
# log-distance model holds, the means agree within the posterior; in a real building each stretch
# is bent its own way and their spread, not the posterior's curvature, is the honest uncertainty.
JACK_BLOCKS = 5
JACK_MIN_SAMPLES = 20  # fewer: blocks of < 4 samples say nothing; no check
JACK_GRID_DIVISOR = 2  # the block means need no fine grid: a quarter of the candidates per level
# the spread is added JACK_SCALE times: a delete-one-block jackknife of spatially correlated
# errors underestimates them (neighbouring blocks share their bias); 2 is what held the truth at
# 95 % on the real BLE recordings (docs/RESULTS.md, "Real radio"), it leaves model-true data alone
JACK_SCALE = 2.0
# Room-scale model discrepancy (Kennedy & O'Hagan 2001): walls, doorways and furniture bend a
# building's field over metres in ways neither the log-distance law nor a fitted residual can
# tell from the AP's position; without a prior on that, the position comes out biased and sure of
# itself (Brynjarsdottir & O'Hagan 2014; behind walls the doorway is where the AP seems to be).
# A fixed covariance is added to the residual's when the AP is inferred. It is not fitted: from
# the same readings it is confounded with the position (modularisation, Liu, Bayarri & Berger
# 2009). Its length is a room's (2 m and 3 m held multiroom's AP less often: a longer field looks
# like path loss), its std what held multiroom's walls (docs/RESULTS.md 0). It is exponential
# (Matérn 1/2), not squared-exponential: a wall is a step of a few dB within centimetres, which a
# smooth field cannot bend to, so a robot in one room read its doorway's steps as the AP's near
# field (multiroom seed 6: AP coverage 0.70 with the smooth term, 0.95 with this one).
DISCREPANCY_KERNEL: KernelName = "matern12"
DISCREPANCY_LENGTH_M = 1.5
DISCREPANCY_STD_DB = 5.0
# ... and only where the maximum-likelihood RBF residual says the world is a building: a field of
# 1.5 dB or more correlated over centimetres to metres. The iid fading of the paper's simulator
# fits millimetres (or a box-long field of a fraction of a dB): there the term would only blur the
# law's gradient (three_aps last 10 % 0.30 -> 0.48 m) and keep rendezvous robots from meeting (a
# robot standing still in iid fading fits 1.0-1.3 dB over 0.1 m: a 1 dB gate cost one its meeting).
ROOM_FIELD_LENGTH_M = (0.05, 5.0)
ROOM_FIELD_MIN_STD_DB = 1.5
# ... or where enough of this robot's own verdicts so far said so: a robot that keeps to one room
# flickers (multiroom: 43-59 % of its hyperparameter refits see a room-scale field), while iid
# fading almost never does (the paper's simulator: 0-1 %, from 60 samples on). With the latest
# verdict alone, a flicker's "no" made a robot sure of an AP metres off, and its channel summary
# then made its peers sure of it too.
ROOM_SHARE = 1.0 / 3.0  # share of the own verdicts that say "building"
ROOM_MIN_VERDICTS = 3  # hyperparameter refits before the share counts
# ... of at least this many samples: before, the fit often stays at its start, a metre-long field
# (the paper's simulator: 28-44 % "building" below 30 samples, 0-19 % at 30-60, 0-1 % after)
ROOM_MIN_SAMPLES = 60
MIX_MIN_WEIGHT = 0.01  # a residual model weighing less is left out of the mixture (not computed)
BB_DRAWS, BB_SEED = 256, 0  # the Bayesian bootstrap of the model weights
WEIGHT_MEMORY = 0.5  # share of the previous refit's model weights kept at each refit

T = TypeVar("T")


@dataclass(frozen=True)
class ResidualModel:
    """A candidate for the residual GP of the Bayesian model: kernel and hyperprior."""

    kind: KernelName
    hyper_prior: HyperPrior | None = None
    discrepancy_std_db: float = 0.0  # the room-scale discrepancy, added where there is a room-scale field


# Indoor shadowing's few dB correlated over about a metre (Gudmundson 1991): the prior a short
# path needs to see a field it cannot identify (docs/RESULTS.md, section 0)
BUILDING_PRIOR = HyperPrior(length=LogNormal(1.0, 0.7), signal_std=LogNormal(2.0, 0.5))
# ``agent.gp.kernel: auto`` (the default): maximum-likelihood RBF (near-iid shadowing, the paper's
# simulator) or Matérn 1/2 under the building prior, whichever predicts held-out stretches of
# the robot's own path better
AUTO_MODELS = (ResidualModel("rbf", None, DISCREPANCY_STD_DB),
               ResidualModel("matern12", BUILDING_PRIOR, DISCREPANCY_STD_DB))


@dataclass(frozen=True)
class BayesFit:
    """A refit of the Bayesian model: hyperparameters and the AP posterior they give."""

    hyper: Hyper  # of the heaviest residual model
    posterior: ApPosterior  # the models' mixture; its covariance includes the discrepancy spread
    spreads: tuple[Array | None, ...] = ()  # per model: the jackknife covariance of its mean (m^2)
    hypers: tuple[Hyper, ...] = ()  # every candidate's latest hyperparameters (warm starts)
    weights: tuple[float, ...] = (1.0,)  # the models' weights in the mixture
    scores: tuple[float, ...] = ()  # their summed held-out log scores at the last hyperparameter refit

    @property
    def model(self) -> int:
        """The heaviest residual model (an index into the candidates)."""
        return int(np.argmax(self.weights))


def fit_bayes(models: tuple[ResidualModel, ...], X: Array, y: Array, w: Array, starts: tuple[Hyper, ...],
              prior: Gaussian2, box: PriorBox, grid: int, levels: int, c_hat: Array | None,
              rng: np.random.Generator, max_fit_samples: int | None, refit_hyper: bool = True,
              spreads: tuple[Array | None, ...] = (), weights: tuple[float, ...] | None = None,
              swarm_room: bool = False) -> BayesFit:
    """Alternate: the AP posterior for fixed kernel hyperparameters, then the hyperparameters by
    the marginal likelihood with the log-distance basis marginalised at the posterior's mode
    (GPML Eq. 2.43; the mode, not the mean: a wide posterior's mean sits mid-box, where the
    log-distance shape fits nothing and the GP would learn to absorb the path loss).
    ``w`` are the samples' weights (:class:`agents.estimation.samples.SampleSet`: a merged sample's noise
    variance is ``s_n^2 / w``, in the hyperparameter fit as in the posterior).
    Several residual ``models`` (``starts``: one start each) are each fitted (MAP under their
    hyperprior) and averaged, weighted by their held-out scores (:func:`held_out_score`,
    pseudo-BMA+: :func:`score_weights`) averaged with the previous ``weights``
    (:func:`smooth_weights`); without a hyperparameter refit the previous ``weights`` and the
    ``starts`` are kept. Each model's discrepancy spread (:func:`jackknife_spread`) is recomputed
    with its hyperparameters, else the previous one in ``spreads`` is kept, and added to its
    posterior. The models' room-scale discrepancy counts only where :func:`room_scale_field`, or
    where ``swarm_room`` (at least half of the robots' verdicts at this AP, see
    ``AgentCore._swarm_room``, or this robot's own verdicts so far: ``RobotEstimator.room_verdict``).
    Pure: safe in a worker thread."""
    rounds = FIRST_FIT_ROUNDS if c_hat is None else int(refit_hyper)
    shared = Shared.of(X)
    if not (swarm_room or room_scale_field(models, starts)):
        models = tuple(replace(m, discrepancy_std_db=0.0) for m in models)
    k = len(models)
    posts: list[ApPosterior | None] = [None] * k
    hypers = starts
    scores: tuple[float, ...] = ()
    if rounds:
        fits = [_fit_hyper(m, X, y, w, h0, prior, box, grid, levels, c_hat, rng, max_fit_samples, rounds, shared)
                for m, h0 in zip(models, starts, strict=True)]
        hypers, posts = tuple(h for h, _ in fits), [p for _, p in fits]
        if k > 1:
            blocks = tuple(held_out_score(m.kind, X, y, w, h, prior, p.mode)
                           for m, (h, p) in zip(models, fits, strict=True))
            weights, scores = smooth_weights(weights, score_weights(blocks)), tuple(float(b.sum()) for b in blocks)
        else:
            weights = (1.0,)
        spreads = ()
    weights = weights if weights is not None else (1.0,) + (0.0,) * (k - 1)
    parts: list[tuple[float, ApPosterior]] = []
    kept: list[Array | None] = []
    for i, (m, h) in enumerate(zip(models, hypers, strict=True)):
        spread = spreads[i] if i < len(spreads) else None
        if weights[i] >= MIX_MIN_WEIGHT:
            post = posts[i] or _posterior(m, X, y, w, h, prior, box, grid, levels, shared)
            if spread is None:
                spread = jackknife_spread(m, X, y, w, h, prior, box, grid, levels)
            parts.append((weights[i], inflate(post, spread)))
        kept.append(spread)
    return BayesFit(hypers[int(np.argmax(weights))], mixture(parts), tuple(kept), hypers, weights, scores)


def room_scale_field(models: tuple[ResidualModel, ...], hypers: tuple[Hyper, ...]) -> bool:
    """Whether the RBF candidate's latest fit (``hypers``: the previous refit's, the defaults
    before the first) is a field of ROOM_FIELD_MIN_STD_DB or more over ROOM_FIELD_LENGTH_M: the
    evidence of a building the room-scale discrepancy waits for. False without an RBF candidate."""
    return room_verdict(models, hypers) is True


def room_verdict(models: tuple[ResidualModel, ...], hypers: tuple[Hyper, ...]) -> bool | None:
    """The RBF candidate's fit as a verdict on a building: True a room-scale field
    (:func:`room_scale_field`); False no field of room length (the paper's iid fading fits
    millimetres); None a field of room length too weak to call, which is what a robot keeping to
    one room fits its walls as and also what one standing still in iid fading fits (0.8-1.4 dB
    over 7-18 cm). False without an RBF candidate."""
    lo, hi = ROOM_FIELD_LENGTH_M
    rbf = [h for m, h in zip(models, hypers, strict=True) if m.kind == "rbf"]
    if any(lo < h.length < hi and h.signal_var >= ROOM_FIELD_MIN_STD_DB**2 for h in rbf):
        return True
    return None if any(lo < h.length < hi for h in rbf) else False


def score_weights(scores: tuple[Array, ...]) -> tuple[float, ...]:
    """Pseudo-BMA+ weights (Yao et al. 2018, Eq. 9): the softmax of each model's summed held-out
    block scores, averaged over Bayesian-bootstrap reweightings of the blocks, so that a lead
    one block alone gives weighs less than one every block agrees on. Weights below
    MIX_MIN_WEIGHT are dropped and the rest renormalised. Deterministic (a fixed draw)."""
    s = np.array(scores)  # (models, blocks)
    alpha = np.random.default_rng(BB_SEED).dirichlet(np.ones(s.shape[1]), BB_DRAWS)
    z = s.shape[1] * alpha @ s.T  # (draws, models)
    p = np.exp(z - z.max(1, keepdims=True))
    return _drop_light((p / p.sum(1, keepdims=True)).mean(0))


def smooth_weights(prev: tuple[float, ...] | None, now: tuple[float, ...]) -> tuple[float, ...]:
    """The new weights averaged with the previous refit's (WEIGHT_MEMORY of them): a maximum
    likelihood fit can jump between local optima from one refit to the next, and an estimate that
    jumps with it misleads whatever steers by it (a rendezvous chased it apart)."""
    if prev is None or len(prev) != len(now):
        return now
    return _drop_light(WEIGHT_MEMORY * np.asarray(prev) + (1.0 - WEIGHT_MEMORY) * np.asarray(now))


def _drop_light(p: Array) -> tuple[float, ...]:
    """Weights ``p`` without those below MIX_MIN_WEIGHT, renormalised."""
    p = np.where(p >= MIX_MIN_WEIGHT, p, 0.0)
    return tuple(float(v) for v in p / p.sum())


def _fit_hyper(m: ResidualModel, X: Array, y: Array, w: Array, hyper: Hyper, prior: Gaussian2,
               box: PriorBox, grid: int, levels: int, c_hat: Array | None, rng: np.random.Generator,
               max_fit_samples: int | None, rounds: int, shared: Shared | None = None) -> tuple[Hyper, ApPosterior]:
    """``rounds`` alternations of (posterior mode, hyperparameters), then the posterior."""
    for _ in range(rounds):
        if c_hat is None:
            c_hat = _posterior(m, X, y, w, hyper, prior, box, grid, levels, shared).mode
        H, r = _basis(X, y, prior, c_hat)
        hyper = fit_hyperparameters(m.kind, X, r, hyper, rng, 0, max_fit_samples, (H, prior.cov), 1.0 / w,
                                    bounds=BAYES_BOUNDS, starts=BAYES_STARTS, screen=True,
                                    hyper_prior=m.hyper_prior)
        c_hat = None
    return hyper, _posterior(m, X, y, w, hyper, prior, box, grid, levels, shared)


def _basis(X: Array, y: Array, prior: Gaussian2, c: Array) -> tuple[Array, Array]:
    """The log-distance basis ``H = [1, 10 log10 |x - c|]`` at AP ``c`` and the residual of its
    prior mean."""
    H = np.column_stack([np.ones(len(y)), log_distance(np.asarray(c)[None, :], X)[0]])
    return H, y - H @ prior.mean


def held_out_score(kind: KernelName, X: Array, y: Array, w: Array, hyper: Hyper, prior: Gaussian2,
                   c: Array) -> Array:
    """Log predictive density of each of JACK_BLOCKS stretches of the path given the others
    (:func:`agents.estimation.gp.block_cv_log_score`, per block), the log-distance weights marginalised at
    AP ``c``: how well a residual model predicts readings where the robot has not been."""
    H, r = _basis(X, y, prior, c)
    return block_cv_log_score(kind, X, r, hyper, _blocks(len(y)), H @ prior.cov @ H.T, 1.0 / w)


def _blocks(n: int) -> NDArray[np.int_]:
    """Labels of JACK_BLOCKS consecutive stretches of ``n`` samples in path order."""
    return np.arange(n) * JACK_BLOCKS // n


def jackknife_spread(m: ResidualModel, X: Array, y: Array, w: Array, hyper: Hyper, prior: Gaussian2,
                     box: PriorBox, grid: int, levels: int) -> Array | None:
    """``(g - 1) / g sum_k (m_k - m_bar)(m_k - m_bar)^T`` over the posterior means ``m_k`` without
    block ``k`` (consecutive samples); None below JACK_MIN_SAMPLES."""
    n = len(y)
    if n < JACK_MIN_SAMPLES:
        return None
    block = _blocks(n)
    g = max(grid // JACK_GRID_DIVISOR, 8)
    means = np.array([_posterior(m, X[block != k], y[block != k], w[block != k], hyper, prior, box,
                                 g, levels).mean for k in range(JACK_BLOCKS)])
    d = means - means.mean(0)
    return (JACK_BLOCKS - 1) / JACK_BLOCKS * (d.T @ d)


def inflate(post: ApPosterior, spread: Array | None) -> ApPosterior:
    """The posterior with ``JACK_SCALE`` times the discrepancy spread added to its covariance."""
    if spread is None:
        return post
    return replace(post, cov=post.cov + JACK_SCALE * spread, discrepancy=JACK_SCALE * spread)


def residual_cov(m: ResidualModel, X: Array, w: Array, hyper: Hyper, r2: Array | None = None) -> Array:
    """``K``: the residual model's covariance of the readings at ``X`` (its kernel, the
    discrepancy term where it is open, the noise ``s_n^2 / w``); ``r2``: ``X``'s pairwise
    squared distances, if already computed."""
    r2 = sqdist(X, X) if r2 is None else r2
    K = kernel_from_sqdist(m.kind, r2, hyper.signal_var, hyper.length)
    if m.discrepancy_std_db > 0.0:
        K += kernel_from_sqdist(DISCREPANCY_KERNEL, r2, m.discrepancy_std_db**2, DISCREPANCY_LENGTH_M)
    K[np.diag_indices(len(X))] += hyper.noise_var / w
    return K


@dataclass(frozen=True)
class Shared:
    """What every posterior of one refit computes from its samples ``X`` alone: the pairwise
    squared distances of the residual kernels and the log-distance rows of the grids (two
    residual models, two hyperparameter rounds: the same level-1 grid each time)."""

    r2: Array
    rows: DistanceRows

    @staticmethod
    def of(X: Array) -> Shared:
        return Shared(sqdist(X, X), DistanceRows(X))


def _posterior(m: ResidualModel, X: Array, y: Array, w: Array, hyper: Hyper, prior: Gaussian2,
               box: PriorBox, grid: int, levels: int, shared: Shared | None = None) -> ApPosterior:
    r2, rows = (shared.r2, shared.rows) if shared is not None else (None, None)
    return ap_posterior(X, y, DenseNoise(residual_cov(m, X, w, hyper, r2)), box, prior, grid=grid, levels=levels,
                        rows=rows)


@dataclass(frozen=True)
class EstimatorConfig:
    kernel: KernelName = "rbf"
    mean: EstimatorMean = "bayes"
    max_samples: int = 300
    retrain_every: int = 10
    warmup_samples: int = 10
    resolutions: tuple[float, ...] = DEFAULT_RESOLUTIONS
    grid: int = 30
    restarts: int = 1  # random restarts of the first fit; periodic refits warm-start only
    apply_lag: int = 5  # samples between starting a background refit and applying it
    max_fit_samples: int = 120  # subset for the periodic hyperparameter refits
    box_half: tuple[float, float] = (3.2, 2.0)  # the arena's size: the AP and the start lie in it
    # bayes: the AP posterior is updated every ``posterior_every`` samples (applied
    # ``posterior_every - 1`` later), the kernel hyperparameters every ``retrain_every``
    posterior_every: int = 5
    residuals: tuple[ResidualModel, ...] = AUTO_MODELS  # bayes: the residual GP's candidates

    @staticmethod
    def from_scenario(agent: AgentConfig, arena: Arena | None = None) -> EstimatorConfig:
        gp, hgp = agent.gp, agent.hgp
        half = (arena.width, arena.height) if arena is not None else EstimatorConfig.box_half
        prior = _hyper_prior(gp.hyperprior)
        residuals: tuple[ResidualModel, ...]
        if gp.kernel == "auto":  # a hyperprior given replaces the building prior
            residuals = (AUTO_MODELS[0], replace(AUTO_MODELS[1], hyper_prior=prior or BUILDING_PRIOR))
        else:
            residuals = (ResidualModel(gp.kernel, prior),)
        # auto: the non-Bayesian means (the paper's method) keep the paper's RBF
        kind: KernelName = "rbf" if gp.kernel == "auto" else gp.kernel
        return EstimatorConfig(kind, gp.mean, gp.max_samples, gp.retrain_every,
                               agent.warmup_samples, tuple(hgp.resolutions), hgp.grid,
                               apply_lag=max(1, gp.retrain_every - 1), box_half=half,
                               residuals=residuals)


def _hyper_prior(cfg: HyperPriorConfig | None) -> HyperPrior | None:
    """The scenario's ``agent.gp.hyperprior`` as the fit's :class:`HyperPrior`."""
    if cfg is None:
        return None

    def ln(v: LogNormalConfig | None) -> LogNormal | None:
        return LogNormal(v.median, v.log_std) if v is not None else None

    return HyperPrior(ln(cfg.length), ln(cfg.signal_std))


@dataclass(frozen=True)
class ApFix:
    """An AP estimate in the robot's own frame; ``ready`` is False before the first fit."""

    ready: bool
    x: float = 0.0
    y: float = 0.0
    var: float = float("inf")
    search: SourceEstimate | None = None
    cov: tuple[float, float, float] | None = None  # (xx, xy, yy); None: isotropic ``var``
    posterior: ApPosterior | None = None

    @property
    def cov2(self) -> Array:
        """The 2x2 covariance (m^2)."""
        return np.array(sym2(self.cov if self.cov is not None else (self.var, 0.0, self.var)))


NOT_READY = ApFix(False)


@dataclass
class _Job:
    start_n: int
    future: Future[tuple[object, float]]  # (the job's result, its CPU ms): see _timed
    hyper: bool  # whether it refits the kernel hyperparameters too


class RobotEstimator:
    """GPs over one robot's own samples, one per AP, all sharing positions.

    ``background=True`` runs refits in a worker thread, ``False`` inline (replay, tests); either
    way a refit started at sample ``n`` is applied when sample ``n + apply_lag`` is added (waiting
    for the worker there if needed), so both modes give bit-identical estimates. A real-time agent
    (``deterministic=False``) never waits: it applies a worker's result at the first sample after
    it is done, which keeps the cycle short but makes the estimates depend on timing, and it
    spaces its refits so the worker stays within ``refit_budget_ms`` of CPU per sample
    (default ``REALTIME_REFIT_MS_PER_SAMPLE``; ``swarm run`` gives each agent its share of the machine).
    """

    def __init__(self, cfg: EstimatorConfig, ap_ids: list[str], seed: int,
                 background: bool = False, deterministic: bool = True) -> None:
        self.cfg = cfg
        self.ap_ids = list(ap_ids)
        # bayes keeps its samples in ``sample_sets``; its GP objects only carry the start hyperparameters
        gp_mean = "constant" if cfg.mean == "bayes" else cfg.mean
        self.gps = {a: GaussianProcess(cfg.kernel, gp_mean, cfg.max_samples) for a in ap_ids}
        self._pending: list[tuple[Array, dict[str, float]]] = []  # samples before the first fit
        self._seed = seed
        self.samples = 0
        self.refits = 0
        self.deterministic = deterministic
        self._pool = (ThreadPoolExecutor(1, thread_name_prefix="refit", initializer=_lower_priority)
                      if background else None)
        if self._pool is not None:
            # the worker thread starts now, not at the first refit: starting it there blocked
            # the cycle until the loaded machine scheduled the new thread (0.3-1.2 s at 50 robots)
            self._pool.submit(int).result()
        self._jobs: dict[str, _Job] = {}
        self._next_start: dict[str, int] = {}  # real time: the sample a next refit may start at
        self._hyper_n: dict[str, int] = {}  # the sample of each AP's last hyperparameter refit
        # real time, per AP, worker CPU (ms): the hyperparameter refits' and the posterior
        # updates' in all (the two accounts of REALTIME_HYPER_SHARE), and the last of each kind
        self._hyper_spent: dict[str, float] = {}
        self._post_spent: dict[str, float] = {}
        self._hyper_last: dict[str, float] = {}
        self._post_last: dict[str, float] = {}
        self.refit_cpu_ms: list[float] = []  # worker CPU of every applied refit
        self._fixes: dict[str, ApFix] = {}
        self.refit_budget_ms = REALTIME_REFIT_MS_PER_SAMPLE
        self.first_fit_spread = 1  # real time: samples the first refit is spread over, by seed
        self.bayes: dict[str, BayesFit] = {}
        self.sample_sets = {a: SampleSet(cfg.max_samples) for a in ap_ids} if cfg.mean == "bayes" else {}
        # set by the caller: the fused channel prior of an AP (asked for only when a refit job
        # starts) and the heading of the own frame in the common reference (orients the prior box)
        self.channel_prior: Callable[[str], Gaussian2] = lambda ap: BASE_PRIOR
        # set by the caller: whether the swarm's verdicts say ``ap``'s field is a building's
        self.swarm_room: Callable[[str], bool] = lambda ap: False
        self.frame_heading = 0.0
        # per AP: (verdicts saying "building", verdicts) of the applied hyperparameter refits
        self._verdicts: dict[str, tuple[int, int]] = {}

    @property
    def is_bayes(self) -> bool:
        return self.cfg.mean == "bayes"

    @property
    def ready(self) -> bool:
        if self.is_bayes:
            return len(self.bayes) == len(self.ap_ids)
        return self.samples >= self.cfg.warmup_samples and all(g.n for g in self.gps.values())

    def _rng(self, ap: str, n: int) -> np.random.Generator:
        # a refit's randomness depends only on (seed, AP, sample count): scheduling-independent
        return np.random.default_rng([self._seed, self.ap_ids.index(ap), n])

    def add(self, position: Array | tuple[float, float], rssi: dict[str, float], schedule: bool = True) -> None:
        """Add one sample (position in the own frame, RSSI per AP seen). ``schedule=False``
        (bayes only: resuming from a checkpoint) adds it without starting refits; call
        :meth:`restore` after the last one."""
        pos = np.asarray(position, dtype=float).reshape(2)
        self.samples += 1
        if self.is_bayes:
            for ap, value in rssi.items():
                if ap in self.sample_sets:
                    self.sample_sets[ap].add(pos, value)
            if schedule:
                self._schedule()
            return
        if not self.ready:
            self._pending.append((pos, dict(rssi)))
            if self.samples >= self.cfg.warmup_samples:
                self._first_fit()
            return
        for ap, value in rssi.items():
            if ap in self.gps:
                self.gps[ap].add(pos, value)
        self._schedule()

    def _first_fit(self) -> None:
        for ap, gp in self.gps.items():
            pts = [(p, r[ap]) for p, r in self._pending if ap in r]
            if len(pts) < 2:
                return  # keep waiting for this AP
            X = np.array([p for p, _ in pts])
            y = np.array([v for _, v in pts])
            gp.fit(X, y, rng=self._rng(ap, self.samples), restarts=self.cfg.restarts)
        self._pending.clear()
        self.refits += 1

    def restore(self, hyper: dict[str, Hyper], models: dict[str, int] | None = None) -> None:
        """After samples added with ``schedule=False``: one refit per AP, inline, with the
        checkpointed kernel ``hyper`` of residual model ``models[ap]`` (a posterior only, no
        hyperparameter search), or as a first fit for an AP without any. The schedule then goes
        on from the current sample."""
        if not self.is_bayes or self.samples < self.cfg.warmup_samples:
            return
        n, models = self.samples, models or {}
        for ap, gp in self.gps.items():
            ss = self.sample_sets[ap]
            if ss.X.shape[0] < 2:
                continue
            box, prior = self._box(), self.channel_prior(ap)
            m = min(models.get(ap, 0), len(self.cfg.residuals) - 1)
            starts = self._starts(ap, gp)
            if ap in hyper:
                starts = (*starts[:m], hyper[ap], *starts[m + 1:])
            self.bayes[ap] = fit_bayes(self.cfg.residuals, ss.X, ss.y, ss.w, starts, prior, box,
                                       self.cfg.grid, len(self.cfg.resolutions),
                                       # any c_hat with no refit: the saved hyperparameters as they are
                                       np.zeros(2) if ap in hyper else None, self._rng(ap, n),
                                       self.cfg.max_fit_samples, refit_hyper=False,
                                       weights=tuple(float(i == m) for i in range(len(starts))))
            self._hyper_n[ap] = n
            self.refits += 1

    def _starts(self, ap: str, gp: GaussianProcess) -> tuple[Hyper, ...]:
        """Each residual model's start: its latest hyperparameters, else the GP's defaults."""
        prev = self.bayes.get(ap)
        return prev.hypers if prev else (gp.hyper,) * len(self.cfg.residuals)

    @property
    def hyper(self) -> dict[str, Hyper]:
        """The kernel hyperparameters in use per AP (bayes), for the checkpoint."""
        return {ap: fit.hyper for ap, fit in self.bayes.items()}

    def room_verdict(self, ap: str) -> bool | None:
        """This robot's own verdict on a building at ``ap``: True where its latest fit says so
        (:func:`room_verdict`) or ROOM_SHARE of its hyperparameter refits of ROOM_MIN_SAMPLES or
        more (at least ROOM_MIN_VERDICTS) did, else the latest fit's (None before the first). True
        is what it tells its peers."""
        fit = self.bayes.get(ap)
        if fit is None:
            return None
        building, total = self._verdicts.get(ap, (0, 0))
        if total >= ROOM_MIN_VERDICTS and building >= ROOM_SHARE * total:
            return True
        return room_verdict(self.cfg.residuals, fit.hypers)

    @property
    def models(self) -> dict[str, int]:
        """The residual model in use per AP (bayes: an index into ``cfg.residuals``)."""
        return {ap: fit.model for ap, fit in self.bayes.items()}

    def samples_of(self, ap: str) -> tuple[Array, Array, Array]:
        """``(X, y, weight)`` of the samples kept for ``ap`` (a merged sample weighs what it merged)."""
        if self.is_bayes:
            ss = self.sample_sets[ap]
            return ss.X, ss.y, ss.w
        gp = self.gps[ap]
        return gp.X, gp.y, np.ones(gp.n)

    def positions(self, ap: str) -> Array:
        """The positions of the samples kept for ``ap`` (merged ones included)."""
        return self.sample_sets[ap].X if self.is_bayes else self.gps[ap].X

    def _box(self) -> PriorBox:
        """The AP's prior in the own frame, from the path so far (merged samples sit inside the
        path: a little wider)."""
        return arena_prior(np.array(self.cfg.box_half), self.frame_heading,
                           np.vstack([np.zeros((1, 2)), *(ss.X for ss in self.sample_sets.values())]))

    def _job(self, ap: str, gp: GaussianProcess, n: int, hyper: bool) -> tuple[object, tuple[object, ...]]:
        if self.is_bayes:
            prev = self.bayes.get(ap)
            ss = self.sample_sets[ap]
            return fit_bayes, (self.cfg.residuals, ss.X.copy(), ss.y.copy(), ss.w.copy(), self._starts(ap, gp),
                               self.channel_prior(ap), self._box(), self.cfg.grid,
                               len(self.cfg.resolutions), prev.posterior.mode if prev else None,
                               self._rng(ap, n), self.cfg.max_fit_samples, hyper,
                               prev.spreads if prev else (), prev.weights if prev else None,
                               self.swarm_room(ap) or self.room_verdict(ap) is True)
        return fit_model, (self.cfg.kernel, self.cfg.mean, gp.X.copy(), gp.y.copy(), gp.hyper,
                           gp.mean_fn, self._rng(ap, n), 0, True, self.cfg.max_fit_samples)

    def _lockstep_kind(self, ap: str, n: int) -> bool:
        """Lockstep: whether the job started at sample ``n`` refits the kernel hyperparameters
        too (every ``retrain_every`` samples)."""
        last = self._hyper_n.get(ap)
        return last is None or n - last >= self.cfg.retrain_every

    def _realtime_kind(self, ap: str, n: int) -> bool | None:
        """Real time: the job to start at sample ``n`` (True: hyperparameters too, False: a
        posterior update), or None to wait: each kind from its own account of ``refit_budget_ms``
        per sample so far, the job included at the cost of the last of its kind (no borrowing
        against samples to come), hyperparameters when REALTIME_HYPER_GROWTH says so."""
        start = self._next_start.get(ap)
        if n < (self._first_start(ap) if start is None else start):
            return None
        last_n = self._hyper_n.get(ap)
        if last_n is None:
            return True  # the first fit
        budget = self.refit_budget_ms * n
        # a restored agent (restore: a posterior from the checkpointed hyperparameters) has no
        # refit cost of its own yet
        hyper = self._hyper_last.get(ap, FIRST_FIT_MS_ESTIMATE)
        wanted = n - last_n >= self.cfg.retrain_every and n >= REALTIME_HYPER_GROWTH * last_n
        # each agent also keeps a seed-dependent part of a refit in reserve: agents that
        # started together would otherwise refit at the same samples and load the machine in bursts
        reserve = hyper * (self._seed % HYPER_STAGGER_STEPS) / HYPER_STAGGER_STEPS
        if wanted and hyper + reserve <= REALTIME_HYPER_SHARE * budget - self._hyper_spent.get(ap, 0.0):
            return True
        # before the first posterior update its cost is not known: the refit's, to be safe
        post = self._post_last.get(ap, hyper)
        return False if post <= (1.0 - REALTIME_HYPER_SHARE) * budget - self._post_spent.get(ap, 0.0) else None

    def _apply(self, ap: str, job: _Job) -> None:
        result, cpu_ms = job.future.result()  # waits if the worker is late: deterministic
        self.refit_cpu_ms.append(cpu_ms)
        spent, last = (self._hyper_spent, self._hyper_last) if job.hyper else (self._post_spent, self._post_last)
        spent[ap] = spent.get(ap, 0.0) + cpu_ms
        last[ap] = cpu_ms
        if isinstance(result, BayesFit):
            self.bayes[ap] = result
            if job.hyper and job.start_n >= ROOM_MIN_SAMPLES:
                building, total = self._verdicts.get(ap, (0, 0))
                said = room_verdict(self.cfg.residuals, result.hypers) is True
                self._verdicts[ap] = (building + said, total + 1)
        else:
            assert isinstance(result, tuple)  # fit_model's (hyper, mean function)
            self.gps[ap].apply(*result)
        self.refits += 1

    def _first_start(self, ap: str) -> int:
        """Real time: the sample of the AP's first refit, spread by seed over ``first_fit_spread``."""
        return self.cfg.warmup_samples + (self._seed + self.ap_ids.index(ap)) % max(1, self.first_fit_spread)

    def _schedule(self) -> None:
        n = self.samples
        every = min(self.cfg.posterior_every, self.cfg.retrain_every) if self.is_bayes else self.cfg.retrain_every
        lag = min(self.cfg.apply_lag, every - 1) if self.is_bayes else self.cfg.apply_lag
        for ap in self.gps:
            job = self._jobs.get(ap)
            due = n >= job.start_n + lag if job is not None else False
            if job is not None and (due if self.deterministic else job.future.done()):
                self._apply(ap, job)
                del self._jobs[ap]
                # real time: at least ``every`` samples apart, and a seed-dependent part of that
                # more, so that agents which started together drift apart
                self._next_start[ap] = job.start_n + every + self._seed % every
        if n < self.cfg.warmup_samples or (self.deterministic and (n - self.cfg.warmup_samples) % every):
            return
        for ap, gp in self.gps.items():
            if ap in self._jobs or self.positions(ap).shape[0] < 2:
                continue
            hyper = self._lockstep_kind(ap, n) if self.deterministic else self._realtime_kind(ap, n)
            if hyper is None:
                continue
            if hyper:
                self._hyper_n[ap] = n
            fn, args = self._job(ap, gp, n, hyper)
            # inline (no worker) it is computed now, but applied at the same sample as a worker's
            # result, so inline and background runs give identical estimates
            self._jobs[ap] = _Job(n, self.run_async(_timed, fn, *args), hyper)

    def locate(self, center: Array | tuple[float, float]) -> dict[str, ApFix]:
        """The AP estimate of every AP: the posterior (bayes), else HGP centred on ``center``."""
        if not self.ready:
            return {a: NOT_READY for a in self.ap_ids}
        if self.is_bayes:
            return {ap: self._fix_of(ap, fit.posterior) for ap, fit in self.bayes.items()}
        out = {}
        for ap, gp in self.gps.items():
            # the paper centres level 1 on the robot; with a path-loss mean we centre it on the
            # fitted source, which may lie beyond the level-1 window around the robot
            src = gp.mean_fn.source
            est = hgp_search(gp, src if src is not None else center, self.cfg.resolutions, self.cfg.grid)
            var = est.var
            if gp.mean_fn.kind == "path_loss":
                # the fitted source's own uncertainty bounds how sharp the HGP peak may claim to be
                var = max(var, min(gp.mean_fn.source_var, 100.0))
            out[ap] = ApFix(True, est.position[0], est.position[1], float(var), est)
        return out

    def _fix_of(self, ap: str, post: ApPosterior) -> ApFix:
        """The same fix object until the posterior changes (callers cache on it)."""
        hit = self._fixes.get(ap)
        if hit is None or hit.posterior is not post:
            hit = self._fixes[ap] = _posterior_fix(post)
        return hit

    def run_async(self, fn: Callable[..., T], *args: object) -> Future[T]:
        """A pure job for the refit worker, or computed inline without one: the refits, and the
        explore planner."""
        if self._pool is None:
            done: Future[T] = Future()
            done.set_result(fn(*args))
            return done
        return self._pool.submit(fn, *args)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


def _lower_priority() -> None:
    """The refit worker yields the CPU to every agent's cycle (a Linux thread has its own nice)."""
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), REFIT_NICE)
    except (OSError, AttributeError):  # not Linux, or not permitted: same priority, still correct
        pass


def _timed(fn: Callable[..., object], *args: object) -> tuple[object, float]:
    """``fn(*args)`` and the CPU milliseconds of the thread that ran it."""
    t0 = time.thread_time()
    result = fn(*args)
    return result, (time.thread_time() - t0) * 1e3


def _posterior_fix(p: ApPosterior) -> ApFix:
    c = p.cov
    return ApFix(True, float(p.mean[0]), float(p.mean[1]), p.var,
                 cov=(float(c[0, 0]), float(c[0, 1]), float(c[1, 1])), posterior=p)
