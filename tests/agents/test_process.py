"""The agent process's loop without zenoh: a gap in the senses is healed from the world's history,
and a sense the fault model withheld is not a gap."""

from __future__ import annotations

import numpy as np

from agents.core import AgentCore
from agents.process import AgentLoop, AgentOptions
from swarm.faults import sense_lost
from swarm.messages import Sense
from tests.agents.test_core import _scenario, _sense

TICKS = 30


def _loop(*sets: str) -> tuple[AgentLoop, list[int], dict[int, Sense]]:
    sc = _scenario(*sets)
    rng = np.random.default_rng(0)
    # what the world published: every tick but those its fault model withheld
    world = {t: _sense(t, rng) for t in range(TICKS) if not sense_lost(sc.faults, sc.seed, 0, t)}
    asked: list[int] = []

    def fetch(since: int) -> list[Sense]:
        asked.append(since)
        return [m for t, m in world.items() if t >= since]

    core = AgentCore("r0", sc)
    return AgentLoop(core, {}, AgentOptions(background_refit=False), None, fetch=fetch), asked, world


def test_a_gap_in_the_senses_is_learnt_from_the_history_once() -> None:
    loop, asked, world = _loop()
    for t in range(5):
        loop.core.absorb(world[t])
    loop.heal(12)  # ticks 5-11 never came
    assert asked == [5] and loop.core.tick == 11 and loop.core.recovered == 7
    loop.heal(12)  # nothing missing any more
    assert asked == [5]
    loop.core.close()


def test_a_sense_the_fault_model_withheld_is_not_a_gap() -> None:
    loop, asked, world = _loop("faults.sense_drop=0.3")
    dropped = next(t for t in range(1, TICKS - 1) if t not in world and t - 1 in world and t + 1 in world)
    for t in sorted(world):
        if t >= dropped:
            break
        loop.core.absorb(world[t])
    loop.heal(dropped + 1)  # only the withheld tick is missing: nothing to ask for
    assert asked == []
    loop.core.close()
