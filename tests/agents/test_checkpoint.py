"""An agent's checkpoint: written as it goes, torn by a kill, resumed by a new core."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agents.checkpoint import Journal, load
from agents.core import AgentCore
from tests.agents.test_core import _scenario, _sense

TICKS = 80


def _run(core: AgentCore, ticks: range, rng: np.random.Generator) -> None:
    for k in ticks:
        if core.on_sense(_sense(k, rng)) is not None:
            core.finish(k)


def test_no_checkpoint_is_none(tmp_path: Path) -> None:
    assert load(tmp_path / "absent.jsonl") is None
    (tmp_path / "empty.jsonl").touch()
    assert load(tmp_path / "empty.jsonl") is None


def test_resumed_core_holds_the_same_samples_seq_and_hyperparameters(tmp_path: Path) -> None:
    path = tmp_path / "r0.jsonl"
    core = AgentCore("r0", _scenario())
    core.journal = Journal(path)
    _run(core, range(TICKS), np.random.default_rng(1))
    core.journal.close()
    ckpt = load(path)
    assert ckpt is not None and ckpt.torn == 0
    assert len(ckpt.senses) == TICKS and ckpt.last_tick == TICKS - 1 and ckpt.seq == core.seq
    assert ckpt.hyper == core.estimator.hyper  # the hyperparameters in use at the end

    resumed = AgentCore("r0", _scenario())
    resumed.restore(ckpt)
    assert resumed.estimator.samples == core.estimator.samples == TICKS
    assert resumed.tick == core.tick and resumed.seq == core.seq
    a, b = core.estimator.sample_sets["ap0"], resumed.estimator.sample_sets["ap0"]
    np.testing.assert_array_equal(a.X, b.X)
    np.testing.assert_array_equal(a.y, b.y)
    assert resumed.heading.mean == pytest.approx(core.heading.mean)
    # one refit with the saved hyperparameters: the AP estimate is where the original's was
    fa, fb = core.fixes["ap0"], resumed.fixes["ap0"]
    assert fb.ready and np.hypot(fa.x - fb.x, fa.y - fb.y) < 0.1
    # the next gossip is new to every peer that heard the dead agent's
    g = resumed.on_sense(_sense(TICKS, np.random.default_rng(2)))
    assert g is not None and g.seq == ckpt.seq + 1


def test_a_torn_last_line_is_skipped_and_counted(tmp_path: Path) -> None:
    path = tmp_path / "r0.jsonl"
    core = AgentCore("r0", _scenario())
    core.journal = Journal(path)
    _run(core, range(20), np.random.default_rng(1))
    core.journal.close()
    with path.open("a") as f:
        f.write('{"sense": {"v": 1, "robot": "r0", "ti')  # SIGKILL in the middle of a write
    ckpt = load(path)
    assert ckpt is not None and ckpt.torn == 1 and len(ckpt.senses) == 20


def test_a_recovered_tick_asked_again_is_estimated_but_not_learnt_twice() -> None:
    core = AgentCore("r0", _scenario())
    rng = np.random.default_rng(1)
    _run(core, range(30), rng)
    s = _sense(30, rng)
    assert core.absorb(s, recovered=True)
    assert core.recovered == 1 and core.skipped == 0 and core.estimator.samples == 31
    g = core.on_sense(s)  # the lockstep world re-sends the tick it waits for
    assert g is not None and g.tick == 30 and core.estimator.samples == 31
    assert core.on_sense(s) is g  # and again: idempotent


@pytest.mark.usefixtures("modelled_cpu")
def test_a_resumed_real_time_core_goes_on_refitting(tmp_path: Path) -> None:
    """A real-time agent resumed from its checkpoint has no refit cost of its own yet (its one
    refit was the checkpoint's posterior): its schedule goes on all the same."""
    path = tmp_path / "r0.jsonl"
    core = AgentCore("r0", _scenario("clock=realtime"))
    core.journal = Journal(path)
    _run(core, range(TICKS), np.random.default_rng(1))
    core.journal.close()
    ckpt = load(path)
    assert ckpt is not None
    resumed = AgentCore("r0", _scenario("clock=realtime"))
    resumed.restore(ckpt)
    refits = resumed.estimator.refits
    _run(resumed, range(TICKS, 3 * TICKS), np.random.default_rng(2))
    assert resumed.estimator.refits > refits and resumed.fixes["ap0"].ready
