"""The Bayesian fit on correlated shadowing: the model-discrepancy check (or a hyperprior) is what
makes its ellipse honest; the scenario's ``agent.gp`` reaches the fit."""

from __future__ import annotations

import numpy as np
import pytest

from agents.estimation.ap_posterior import BASE_PRIOR, PriorBox, log_distance
from agents.estimation.gp import Hyper, HyperPrior, LogNormal
from agents.estimation.kernels import kernel
from agents.estimation.relative import CHI2_95_2D
from agents.estimator import (
    AUTO_MODELS,
    JACK_SCALE,
    MIX_MIN_WEIGHT,
    EstimatorConfig,
    ResidualModel,
    fit_bayes,
    score_weights,
    smooth_weights,
)
from swarm.scenario import load_scenario
from tests.conftest import SCENARIOS

D0, ETA = -20.0, 3.0
SHADOW_STD, SHADOW_LENGTH, MULTIPATH_STD = 2.0, 1.0, 2.0  # dB, m, dB: the realistic scenario's
BUILDING = HyperPrior(length=LogNormal(1.0, 0.7), signal_std=LogNormal(2.0, 0.5))
TRIALS, SAMPLES, STEP_STD = 24, 50, 0.04  # a random walk of about 0.3 m: far shorter than the field


def _coverage(models: tuple[ResidualModel, ...], discrepancy: bool = True) -> float:
    """Share of trials whose 95 % ellipse holds the AP, on an exponentially correlated field
    (``discrepancy=False``: the posterior's own covariance, without the jackknife spread)."""
    rng = np.random.default_rng(3)
    box = PriorBox(np.zeros(2), np.array([3.0, 2.0]))
    hits = []
    for k in range(TRIALS):
        c = rng.uniform([-2.0, -1.5], [2.0, 1.5])
        X = np.cumsum(rng.normal(0.0, STEP_STD, (SAMPLES, 2)), axis=0)
        field = kernel("matern12", X, X, SHADOW_STD**2, SHADOW_LENGTH) + 1e-9 * np.eye(SAMPLES)
        y = (D0 + ETA * log_distance(c[None], X)[0] + np.linalg.cholesky(field) @ rng.normal(size=SAMPLES)
             + rng.normal(0.0, MULTIPATH_STD, SAMPLES))
        fit = fit_bayes(models, X, y, np.ones(SAMPLES), (Hyper(),) * len(models), BASE_PRIOR, box, 30, 4,
                        None, np.random.default_rng(k), 120)
        e = fit.posterior.mean - c
        cov = fit.posterior.cov
        if not discrepancy and fit.spreads[0] is not None:
            cov = cov - JACK_SCALE * fit.spreads[0]
        hits.append(e @ np.linalg.solve(cov, e) <= CHI2_95_2D)
    return float(np.mean(hits))


def test_the_discrepancy_check_makes_the_default_honest_on_correlated_shadowing() -> None:
    """Maximum likelihood at the posterior's mode lets the AP position absorb the field's slow part
    and reports no field: the posterior alone is overconfident (0.875 here). The jackknife spread
    of the default fit restores the coverage; so does the building hyperprior."""
    rbf = (ResidualModel("rbf"),)
    raw, checked = _coverage(rbf, discrepancy=False), _coverage(rbf)
    assert 0.88 <= checked <= 1.0
    assert raw < checked - 0.05
    assert 0.88 <= _coverage((ResidualModel("matern12", BUILDING),)) <= 1.0
    assert 0.88 <= _coverage(AUTO_MODELS) <= 1.0


def test_scenario_gp_section_reaches_the_fit() -> None:
    sc = load_scenario(SCENARIOS / "multiroom.yaml", ["agent.gp.kernel=matern12",
                                                      "agent.gp.hyperprior.length={median: 1.0, log_std: 0.7}",
                                                      "agent.gp.hyperprior.signal_std={median: 2.0, log_std: 0.5}"])
    cfg = EstimatorConfig.from_scenario(sc.agent, sc.arena)
    assert cfg.kernel == "matern12" and cfg.residuals == (ResidualModel("matern12", BUILDING),)
    default = EstimatorConfig.from_scenario(load_scenario(SCENARIOS / "paper_3robots.yaml").agent)
    assert default.kernel == "rbf" and default.residuals == AUTO_MODELS
    pinned = load_scenario(SCENARIOS / "paper_3robots.yaml", ["agent.gp.kernel=rbf"])
    assert EstimatorConfig.from_scenario(pinned.agent).residuals == (ResidualModel("rbf"),)


def test_model_weights_follow_held_out_scores_and_move_gradually() -> None:
    """Equal block scores: equal weights; a lead every block agrees on: (nearly) all the weight;
    a lead from one block alone: less than the same total lead spread over all blocks (pseudo-BMA+).
    Weights keep half of the previous refit's and never keep a model below MIX_MIN_WEIGHT."""
    same = np.array([-100.0, -90.0, -95.0, -99.0, -97.0])
    assert score_weights((same, same)) == pytest.approx((0.5, 0.5))
    assert score_weights((same, same - 3.0)) == (1.0, 0.0)
    one_block = score_weights((same, same + np.array([4.0, 0.0, 0.0, 0.0, 0.0])))
    every_block = score_weights((same, same + 0.8))
    assert 0.5 < one_block[1] < every_block[1] < 1.0
    assert smooth_weights(None, (0.2, 0.8)) == (0.2, 0.8)
    assert smooth_weights((1.0, 0.0), (0.0, 1.0)) == pytest.approx((0.5, 0.5))
    w = smooth_weights((1.0, 0.0), (1.0 - MIX_MIN_WEIGHT, MIX_MIN_WEIGHT))
    assert w == (1.0, 0.0)
