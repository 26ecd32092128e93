"""Link faults (scenario ``faults``): reproducible draws, and lockstep that never waits for a
message the fault model dropped."""

from __future__ import annotations

from pathlib import Path

import pytest

from swarm.faults import gossip_sent_at, sense_lost
from swarm.scenario import Faults, load_scenario
from tests.swarm.conftest import PAPER, run_paper


def test_draws_are_reproducible_and_at_the_asked_rate() -> None:
    f = Faults(gossip_drop=0.2, sense_drop=0.1, gossip_delay_ticks=3)
    lost = [sense_lost(f, 7, r, t) for r in range(3) for t in range(2000)]
    assert lost == [sense_lost(f, 7, r, t) for r in range(3) for t in range(2000)]  # same seed, same draws
    assert 0.085 < sum(lost) / len(lost) < 0.115
    sent = [gossip_sent_at(f, 7, 1, t) for t in range(2000)]
    assert sent[:3] == [None, None, None]  # nothing is three ticks old yet
    assert all(s is None or s == t - 3 for t, s in enumerate(sent))
    # a gossip goes out only if both its tick and the sending tick were sensed, and it was not dropped
    share = sum(s is not None for s in sent) / len(sent)
    assert 0.8 * 0.9 * 0.9 - 0.04 < share < 0.8 * 0.9 * 0.9 + 0.04
    assert all(gossip_sent_at(Faults(), 7, 1, t) == t for t in range(50))  # no faults: every tick's own


def test_faulty_lockstep_core_never_waits_for_dropped_gossip() -> None:
    from swarm.experiments.offline import simulate

    sc = load_scenario(PAPER, ["ticks=120", "faults.gossip_drop=0.2", "faults.sense_drop=0.05",
                               "faults.gossip_delay_ticks=2"])
    waited: list[tuple[int, str, set[str]]] = []

    def check(tick: int, cores: dict) -> None:
        for rid, core in cores.items():
            if core.tick == tick and (w := core.waiting_for(tick)):
                waited.append((tick, rid, w))

    run = simulate(sc, on_tick=check)
    assert waited == []  # every gossip a core would wait for had arrived
    ages = [n.age_ticks for e in run.estimates for n in e.neighbors.values()]
    assert min(ages) >= 2 and max(ages) > 2  # delayed by two ticks, older when one was dropped
    per_tick = len(run.estimates) / (3 * 120)
    assert 0.9 < per_tick < 1.0  # about 5 % of the senses lost: no estimate for those ticks


@pytest.mark.integration
def test_faulty_distributed_lockstep_equals_the_in_process_run(tmp_path: Path) -> None:
    """The agents and the world apply the same draws: no deadline is missed, and the multi-process
    run gives the in-process run's files byte for byte. Seed 10 loses a robot's sense of the last
    tick too: the logger must not wait for that robot's last estimate."""
    import json

    from swarm.experiments.offline import simulate

    sets = ["seed=10", "ticks=60", "metrics.warmup_ticks=5", "faults.gossip_drop=0.2", "faults.sense_drop=0.05",
            "faults.gossip_delay_ticks=1"]
    out = tmp_path / "run"
    res = run_paper(out, *sets)
    assert res.returncode == 0, res.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["deadline_misses"] == 0 and summary["ticks_completed"] == 60
    assert summary["samples_lost"] == 0  # a sense the world dropped was never published: not lost by an agent
    # the senders' own counts of what the fault model withheld, from the same draws
    due = [(r, t) for r in range(3) for t in range(60) if not sense_lost(Faults(sense_drop=0.05), 10, r, t)]
    f = load_scenario(out / "scenario.yaml").faults
    assert summary["faults_injected"] == {
        "senses_dropped": 180 - len(due),
        "gossip_dropped": sum(gossip_sent_at(f, 10, r, t) is None for r, t in due)}
    assert any(sense_lost(Faults(sense_drop=0.05), 10, r, 59) for r in range(3))
    # the logger ended on its own once everything due was in, not after waiting for the lost one
    assert "end of run (60 ticks)" in (out / "logs" / "logger.log").read_text()
    (tmp_path / "offline").mkdir()
    simulate(load_scenario(out / "scenario.yaml"), tmp_path / "offline")
    for name in ("estimates.csv", "ap_estimates.csv", "truth.csv", "sense.csv"):
        assert (tmp_path / "offline" / name).read_bytes() == (out / name).read_bytes(), name
