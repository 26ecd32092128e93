"""The information limit (``swarm.experiments.oracle``): told the channel, or given only its prior."""

from __future__ import annotations

from pathlib import Path

from swarm.experiments.bench_runs import SCENARIOS
from swarm.experiments.offline import simulate
from swarm.experiments.oracle import oracle_run
from swarm.scenario import load_scenario


def test_the_channel_prior_oracle_covers_a_mid_arena_ap_every_time(tmp_path: Path) -> None:
    """8 dB of shadowing, the AP mid-arena (where the robots' prior is densest): the exact
    posterior told the channel holds the truth at about its level, the same posterior with only
    the channel's prior holds it every time and errs more. That is why the fixed-truth noise sweep
    cannot judge calibration, and ``swarm bench calibration`` draws its truths."""
    sc = load_scenario(SCENARIOS / "paper_noise_8db.yaml", ["seed=3", "ticks=120"])
    simulate(sc, tmp_path)
    known, prior = oracle_run(tmp_path, sc, 4), oracle_run(tmp_path, sc, 4, "prior")
    assert 0.85 <= known["ap_coverage95"] < 0.95
    assert prior["ap_coverage95"] == 1.0 and prior["rel_coverage95"] == 1.0
    assert prior["ap_ale_mean_m"] > known["ap_ale_mean_m"]
    assert prior["rel_rmse_m"] > known["rel_rmse_m"]
