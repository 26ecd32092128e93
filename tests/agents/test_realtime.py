"""The real-time budgets of one agent, alone or sharing a machine (agents/realtime.py)."""

import pytest

from agents.realtime import (
    CYCLE_MS_ESTIMATE,
    FIRST_FIT_MS_ESTIMATE,
    GOSSIP_BUDGET_PER_CORE_S,
    GOSSIP_BUDGET_PER_S,
    MACHINE_REFIT_MS_MAX,
    REALTIME_REFIT_MS_PER_SAMPLE,
    REFIT_BUSY_TARGET,
    REFIT_MIN_SHARE,
    Budgets,
)


def test_an_agent_alone_takes_the_per_agent_budgets_and_does_not_spread_its_first_refit() -> None:
    """Without a machine's share (``swarm agent``) the small per-agent budget; alone on a known
    machine, the share's cap."""
    assert Budgets() == Budgets(REALTIME_REFIT_MS_PER_SAMPLE, GOSSIP_BUDGET_PER_S, 1)
    assert Budgets.for_machine(1, 10.0, 2) == Budgets(MACHINE_REFIT_MS_MAX, GOSSIP_BUDGET_PER_S, 1)


@pytest.mark.parametrize(("robots", "rate_hz", "refit", "gossip", "spread"),
                         [(3, 30.0, 13.06, 100.0, 4), (10, 30.0, 2.17, 100.0, 15), (50, 10.0, 0.3, 50.0, 40)])
def test_agents_sharing_two_cores_share_them(robots: int, rate_hz: float, refit: float, gossip: float,
                                             spread: int) -> None:
    """The README's numbers: each agent's refit CPU, gossips a second and first-refit spread."""
    b = Budgets.for_machine(robots, rate_hz, 2)
    assert b.refit_ms_per_sample == pytest.approx(refit, abs=0.01)
    assert (b.gossip_per_s, b.first_fit_spread) == (gossip, spread)


@pytest.mark.parametrize("robots", [2, 5, 10, 20, 50, 100])
def test_the_shares_fit_the_machine(robots: int) -> None:
    """Whatever the swarm's size, on 2 cores at 10 Hz: the refits take what REFIT_BUSY_TARGET of
    the cores leaves after the cycles (at least the floor), the swarm's gossip stays within the
    machine's, and the first refits (one per agent) fit in the cores' idle part over the spread."""
    cores, rate = 2, 10.0
    b = Budgets.for_machine(robots, rate, cores)
    cycles = robots * rate * CYCLE_MS_ESTIMATE  # ms of CPU a second
    floor = REFIT_MIN_SHARE * cores * 1e3
    assert robots * rate * b.refit_ms_per_sample == pytest.approx(
        min(max(REFIT_BUSY_TARGET * cores * 1e3 - cycles, floor), robots * rate * MACHINE_REFIT_MS_MAX))
    assert robots * b.gossip_per_s <= GOSSIP_BUDGET_PER_CORE_S * cores and b.gossip_per_s <= GOSSIP_BUDGET_PER_S
    idle = max(cores * 1e3 - cycles, floor)
    burst = robots * FIRST_FIT_MS_ESTIMATE / (b.first_fit_spread / rate)  # ms of CPU a second
    assert burst <= idle and (b.first_fit_spread == 1 or burst * b.first_fit_spread / (b.first_fit_spread - 1) > idle)
