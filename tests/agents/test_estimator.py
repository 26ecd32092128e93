"""The Bayesian fit on correlated shadowing and behind walls: the model-discrepancy check, the
room-scale discrepancy term (or a hyperprior) are what make its ellipse honest; the scenario's
``agent.gp`` reaches the fit."""

from __future__ import annotations

import itertools
import math
from concurrent.futures import Future
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from agents import estimator
from agents.core import AgentCore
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
    room_scale_field,
    room_verdict,
    score_weights,
    smooth_weights,
)
from agents.realtime import CYCLE_MS_ESTIMATE, Budgets
from swarm.experiments.offline import run_folder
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
    # both candidates carry the room-scale discrepancy; a pinned kernel has none
    assert [m.discrepancy_std_db for m in AUTO_MODELS] == [estimator.DISCREPANCY_STD_DB] * 2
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


def test_the_room_scale_discrepancy_widens_the_ap_posterior_only_where_it_is_given() -> None:
    """Same readings, same hyperparameters: the discrepancy's field is added to the residual
    covariance, so the AP posterior is wider; a model without it is unchanged."""
    rng = np.random.default_rng(5)
    X = np.cumsum(rng.normal(0.0, 0.1, (SAMPLES, 2)), axis=0)
    c = np.array([1.5, 0.5])
    y = D0 + ETA * log_distance(c[None], X)[0] + rng.normal(0.0, MULTIPATH_STD, SAMPLES)
    box = PriorBox(np.zeros(2), np.array([3.0, 2.0]))
    args = (X, y, np.ones(SAMPLES), Hyper(4.0, 1.0, 4.0), BASE_PRIOR, box, 30, 4)
    plain = estimator._posterior(ResidualModel("matern12", BUILDING), *args)
    wide = estimator._posterior(ResidualModel("matern12", BUILDING, 3.0), *args)
    assert np.linalg.det(wide.cov) > 1.2 * np.linalg.det(plain.cov)
    again = estimator._posterior(ResidualModel("matern12", BUILDING, 0.0), *args)
    assert np.array_equal(again.cov, plain.cov) and np.array_equal(again.mean, plain.mean)


def test_the_swarm_verdict_opens_the_room_scale_discrepancy_where_the_own_fit_does_not() -> None:
    """Iid readings: the robot's own RBF start is millimetres (no building), so its fit has no
    discrepancy; told by the swarm that the field is a building's, the same fit has it, wider."""
    rng = np.random.default_rng(6)
    X = np.cumsum(rng.normal(0.0, 0.1, (SAMPLES, 2)), axis=0)
    y = D0 + ETA * log_distance(np.array([[1.5, 0.5]]), X)[0] + rng.normal(0.0, MULTIPATH_STD, SAMPLES)
    box = PriorBox(np.zeros(2), np.array([3.0, 2.0]))
    iid = (Hyper(4.0, 0.004, 4.0), Hyper(4.0, 1.0, 4.0))
    assert not room_scale_field(AUTO_MODELS, iid)

    def fit(swarm_room: bool) -> estimator.BayesFit:
        return fit_bayes(AUTO_MODELS, X, y, np.ones(SAMPLES), iid, BASE_PRIOR, box, 30, 4, np.zeros(2),
                         np.random.default_rng(0), None, refit_hyper=False, weights=(1.0, 0.0),
                         swarm_room=swarm_room)

    alone, told = fit(False), fit(True)
    assert np.linalg.det(told.posterior.cov) > 1.2 * np.linalg.det(alone.posterior.cov)


def test_a_robot_remembers_its_own_building_verdicts() -> None:
    """A third of the robot's hyperparameter refits of ROOM_MIN_SAMPLES or more (at least
    ROOM_MIN_VERDICTS) saying "building" make its verdict "building" while the latest says "no";
    earlier refits and posterior-only updates do not count."""
    rng = np.random.default_rng(6)
    X = np.cumsum(rng.normal(0.0, 0.1, (SAMPLES, 2)), axis=0)
    y = D0 + ETA * log_distance(np.array([[1.5, 0.5]]), X)[0] + rng.normal(0.0, MULTIPATH_STD, SAMPLES)
    room, iid = (Hyper(4.0, 1.0, 4.0),) * 2, (Hyper(4.0, 0.004, 4.0), Hyper(4.0, 1.0, 4.0))
    base = fit_bayes(AUTO_MODELS, X, y, np.ones(SAMPLES), iid, BASE_PRIOR, PriorBox(np.zeros(2), np.array([3.0, 2.0])),
                     16, 2, np.zeros(2), np.random.default_rng(0), None, refit_hyper=False)
    est = estimator.RobotEstimator(EstimatorConfig(), ["ap0"], seed=1)
    m = estimator.ROOM_MIN_SAMPLES

    def verdict_after(hypers: tuple[Hyper, ...], n: int, hyper: bool = True) -> bool | None:
        done: Future[tuple[object, float]] = Future()
        done.set_result((replace(base, hypers=hypers), 0.0))
        est._apply("ap0", estimator._Job(n, done, hyper))
        return est.room_verdict("ap0")

    assert verdict_after(room, m - 20) is True  # the latest fit says so
    assert verdict_after(room, m - 10) is True
    assert verdict_after(iid, m) is False  # the two before ROOM_MIN_SAMPLES do not count
    assert verdict_after(room, m + 5, hyper=False) is True and verdict_after(iid, m + 6, hyper=False) is False
    assert verdict_after(room, m + 10) is True
    assert verdict_after(iid, m + 20) is True  # 1 of 3 said "building"
    assert verdict_after(iid, m + 30) is False  # 1 of 4
    est.close()


def test_a_room_scale_field_is_a_correlated_rbf_residual_of_a_few_decibels() -> None:
    """The iid fading of the paper's simulator fits millimetres, a path loss the basis missed a
    box-long field, a rendezvous robot standing still in iid fading 1.0-1.3 dB over 0.1 m: none
    is a building's."""
    rbf, matern = ResidualModel("rbf"), ResidualModel("matern12", BUILDING)

    def field(length: float, std: float) -> bool:
        return room_scale_field((rbf, matern), (Hyper(std**2, length, 4.0), Hyper(4.0, 1.0, 4.0)))

    assert field(0.3, 2.0) and field(2.0, 1.6)
    assert not field(0.004, 2.0) and not field(20.0, 2.0) and not field(0.1, 1.3)
    assert not room_scale_field((matern,), (Hyper(4.0, 0.3, 4.0),))

    def verdict(length: float, std: float) -> bool | None:
        return room_verdict((rbf, matern), (Hyper(std**2, length, 4.0), Hyper(4.0, 1.0, 4.0)))

    # a weak field of room length cannot tell a robot in one room from one standing still
    assert verdict(0.3, 2.0) is True and verdict(0.1, 1.3) is None and verdict(0.15, 0.9) is None
    assert verdict(0.004, 2.0) is False and verdict(20.0, 2.0) is False
    assert room_verdict((matern,), (Hyper(4.0, 0.3, 4.0),)) is False


def _multiroom_coverage(tmp_path: Path, name: str, seed: int = 4) -> tuple[float, float]:
    sc = load_scenario(SCENARIOS / "multiroom.yaml", [f"seed={seed}", "ticks=300"])
    summary = run_folder(sc, tmp_path / name)
    return float(summary["ap_coverage95"]), float(summary["rel_coverage95"])


@pytest.mark.timeout(300)
def test_the_room_scale_discrepancy_holds_the_ap_behind_walls(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """multiroom seed 4 (300 ticks): behind walls a doorway looks like the AP, and without a
    discrepancy term the posterior is sure of it (AP / relative coverage 0.67 / 0.87 here); with
    it, 0.93 / 1.00. (With every grid level refined, session 26's code: 0.58 / 0.75 and 0.82 / 0.88.)"""
    ap, rel = _multiroom_coverage(tmp_path, "default")
    monkeypatch.setattr(estimator, "ROOM_FIELD_MIN_STD_DB", np.inf)  # never a room-scale field
    ap_none, rel_none = _multiroom_coverage(tmp_path, "none")
    assert rel >= 0.85 and rel > rel_none + 0.1
    assert ap > ap_none + 0.2


@pytest.mark.timeout(600)
def test_the_swarms_verdict_widens_where_a_robots_own_room_hides_the_walls(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """multiroom seed 6 (300 ticks): one robot's own fits keep saying "no building" while both
    peers' say "building", and every robot's fits flicker. AP / relative coverage here: 0.83 /
    0.89 by default; 0.56 / 0.65 without the peers' verdicts; 0.71 / 0.78 with only the latest
    fit's verdict of each robot (no memory of its earlier ones); 0.63 / 0.77 with a smooth
    (squared-exponential) discrepancy, which cannot bend to a wall's step."""
    ap, rel = _multiroom_coverage(tmp_path, "votes", seed=6)
    with monkeypatch.context() as m:
        m.setattr(estimator, "DISCREPANCY_KERNEL", "rbf")
        ap_smooth, rel_smooth = _multiroom_coverage(tmp_path, "smooth", seed=6)
    with monkeypatch.context() as m:
        m.setattr(AgentCore, "_swarm_room", lambda self, ap: False)
        ap_alone, rel_alone = _multiroom_coverage(tmp_path, "alone", seed=6)
    monkeypatch.setattr(estimator, "ROOM_MIN_VERDICTS", 10**9)  # the latest verdict only
    ap_latest, rel_latest = _multiroom_coverage(tmp_path, "latest", seed=6)
    assert ap > ap_smooth + 0.1 and rel > rel_smooth + 0.05
    assert ap > ap_alone + 0.05 and rel > rel_alone + 0.1
    assert ap > ap_latest + 0.05 and rel > rel_latest + 0.1


def _kinds(deterministic: bool, budget_ms: float) -> tuple[list[tuple[int, bool]], list[float]]:
    """(start sample, hyperparameter refit?) of every job of one AP, and the jobs' worker CPU, over
    140 samples of a random walk in the log-distance law (inline refits, modelled CPU)."""
    est = estimator.RobotEstimator(EstimatorConfig(), ["ap0"], seed=1, deterministic=deterministic)
    est.refit_budget_ms = budget_ms
    rng = np.random.default_rng(2)
    X = np.cumsum(rng.normal(0.0, 0.05, (140, 2)), axis=0)
    y = D0 + ETA * log_distance(np.array([[1.0, 0.5]]), X)[0] + rng.normal(0.0, 2.0, 140)
    kinds: list[tuple[int, bool]] = []
    for x, v in zip(X, y, strict=True):
        est.add(x, {"ap0": float(v)})
        if (job := est._jobs.get("ap0")) is not None and (not kinds or kinds[-1][0] != job.start_n):
            kinds.append((job.start_n, job.hyper))
    return kinds, est.refit_cpu_ms


def test_timed_reads_the_cpu_of_the_thread_that_ran_the_job() -> None:
    result, cpu_ms = estimator._timed(lambda n: sum(k * k for k in range(n)), 200_000)
    assert result == sum(k * k for k in range(200_000)) and cpu_ms > 0.0


@pytest.mark.usefixtures("modelled_cpu")
def test_real_time_spends_its_refit_budget_on_posterior_updates() -> None:
    """Lockstep refits the hyperparameters every ``retrain_every`` samples. Real time refits them
    only once the samples have grown by REALTIME_HYPER_GROWTH; every other job is a posterior
    update."""
    lock, _ = _kinds(True, estimator.REALTIME_REFIT_MS_PER_SAMPLE)
    assert [n for n, h in lock if h] == list(range(10, 141, 10))
    assert all(not h for n, h in lock if n % 10)
    rt, _ = _kinds(False, estimator.REALTIME_REFIT_MS_PER_SAMPLE)
    hyper = [k for k, (_, h) in enumerate(rt) if h]
    assert hyper[0] == 0 and len(hyper) >= 2 and len(rt) > 2 * len(hyper)
    for a, b in itertools.pairwise(hyper):
        assert rt[b][0] >= estimator.REALTIME_HYPER_GROWTH * rt[a][0]


@pytest.mark.usefixtures("modelled_cpu")
@pytest.mark.parametrize("budget", [1.0, estimator.REALTIME_REFIT_MS_PER_SAMPLE])
def test_real_time_refits_never_borrow_against_samples_to_come(budget: float) -> None:
    """Each real-time job starts only once the account of its kind (REALTIME_HYPER_SHARE of the
    budget for hyperparameter refits, the rest for posterior updates) pays for the jobs of that
    kind before it plus one more at the last one's cost: on a budget that pays for a refit in a
    few hundred samples (50 robots on two cores) the run's last refit is not paid after it."""
    rt, cpu = _kinds(False, budget)
    assert rt[0][0] == 10  # an agent alone on its machine does not spread its first refit
    share = {True: estimator.REALTIME_HYPER_SHARE, False: 1.0 - estimator.REALTIME_HYPER_SHARE}
    for k in range(1, len(rt)):
        n, hyper = rt[k]
        same = [c for (_, h), c in zip(rt[:k], cpu[:k], strict=True) if h == hyper]
        projected = same[-1] if same else cpu[0]  # a first posterior update: the refit's cost
        assert sum(same) + projected <= share[hyper] * budget * n
    # 4 ms a sample pays for jobs all along; 1 ms for the first fit and perhaps one more
    assert len(rt) > (5 if budget == estimator.REALTIME_REFIT_MS_PER_SAMPLE else 0)


@pytest.mark.usefixtures("modelled_cpu")
def test_three_robots_share_of_two_cores_pays_for_the_refits_the_growth_rule_asks_for() -> None:
    """At 3 robots and 30 Hz on two cores an agent's share of the machine (13 ms a sample) starts
    each hyperparameter refit within ``posterior_every`` samples of where REALTIME_HYPER_GROWTH
    wants it; the per-agent budget (4 ms) paid for the second one only 34 samples late."""
    cfg = EstimatorConfig()
    share = Budgets.for_machine(3, 30.0, 2).refit_ms_per_sample
    for budget, on_time in ((share, True), (estimator.REALTIME_REFIT_MS_PER_SAMPLE, False)):
        rt, _ = _kinds(False, budget)
        hyper = [n for n, h in rt if h]
        wanted = [max(math.ceil(estimator.REALTIME_HYPER_GROWTH * a), a + cfg.retrain_every) for a in hyper]
        late = [b - w for w, b in zip(wanted, hyper[1:], strict=False)]
        assert len(late) >= 2 and (max(late) <= cfg.posterior_every) == on_time


def test_real_time_first_refits_of_a_swarm_are_spread_over_the_burst_window() -> None:
    """50 agents that start together on two cores first refit over consecutive samples, about as
    many at each, at most as fast as the cores' idle part pays for them; 3 robots barely wait."""
    def firsts(robots: int, rate_hz: float) -> list[int]:
        share = Budgets.for_machine(robots, rate_hz, 2)
        out = []
        for k in range(robots):
            est = estimator.RobotEstimator(EstimatorConfig(), ["ap0"], seed=7000 + k, deterministic=False)
            est.refit_budget_ms, est.first_fit_spread = share.refit_ms_per_sample, share.first_fit_spread
            out.append(est._first_start("ap0"))
        return out

    swarm = firsts(50, 10.0)
    spread = Budgets.for_machine(50, 10.0, 2).first_fit_spread
    assert sorted(set(swarm)) == list(range(10, 10 + spread))
    assert max(swarm.count(n) for n in swarm) <= math.ceil(50 / spread)
    # the first fits' CPU a second, on top of the cycles', within the two cores
    burst = 50 * estimator.FIRST_FIT_MS_ESTIMATE / (spread / 10.0)
    assert burst + 50 * 10.0 * CYCLE_MS_ESTIMATE <= 2e3
    assert max(firsts(3, 30.0)) <= 13
