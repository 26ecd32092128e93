"""The real-time budgets of an agent, in one place (imported by the launcher, so nothing heavy here).

In lockstep none of these apply: every tick is estimated, gossiped and refitted on schedule.
"""

from __future__ import annotations

from dataclasses import dataclass, field

# A refit's worker CPU spread over at least this many milliseconds per sample (split in the two
# accounts below: a 100 ms hyperparameter refit then at most every 50 samples, not every 10), so
# N agents fit on a small machine; ``swarm run``
# lowers it to each agent's share when many agents share the machine (1.0 ms cost 3 robots at
# 30 Hz 1.39x lockstep's RMSE with both residual models, RESULTS 15).
REALTIME_REFIT_MS_PER_SAMPLE = 4.0
# Peers' gossips an agent takes in per second, at most: each agent gossips every k-th tick
# (staggered by robot). Gossip traffic grows as N^2; a pose k ticks old is off by at most
# k * max_speed * dt.
GOSSIP_BUDGET_PER_S = 100.0
# How a real-time agent spends that budget, per AP. It is two accounts, never borrowed against
# samples to come: hyperparameter refits may spend REALTIME_HYPER_SHARE of budget x samples, and
# posterior updates the rest, each job starting only once its account pays for it at the cost of
# the last job of its kind. The hyperparameters are refitted once the samples have grown by
# REALTIME_HYPER_GROWTH since the last such refit; every other job is a posterior update (a
# quarter to a third of a refit's cost). Hyperparameters move slowly, the posterior takes every
# new sample in. One account for both let a late 450 ms refit (150 samples, 3 robots) freeze an
# agent's estimate for 100 samples. In lockstep none of this applies: the posterior is updated
# every ``posterior_every`` samples and the hyperparameters every ``retrain_every``.
REALTIME_HYPER_GROWTH = 1.5
REALTIME_HYPER_SHARE = 0.5
# A hyperparameter refit also waits until the account holds a seed-dependent k / this of one more
# refit (k = seed mod this): with the same costs, 10 agents that started together refitted at the
# same samples (80 and 160) and skipped 3-9 % of their ticks in those bursts. Measured with it:
# 2.1-11.2 %, no better (RESULTS 8, session 21); the skips there come from the spent budget.
HYPER_STAGGER_STEPS = 16
# Agents that start together reach their warm-up together: their first refits, all at once, held
# 50 robots' cycles back for a second (a third of the agent-ticks of ticks 10-20 skipped). In real
# time each agent's first refit of an AP waits a seed-dependent part of FIRST_FIT_MS_ESTIMATE /
# (FIRST_FIT_BURST * its per-sample budget) samples: the swarm's first refits may draw on the
# machine at FIRST_FIT_BURST times the steady refit rate (10 samples at 50 robots and 10 Hz, none
# at 3 robots; spread over 20, the later ones reached 20 samples, where a fit costs twice as
# much: coverage 0.96, not 0.999). FIRST_FIT_MS_ESTIMATE: a first refit's worker CPU, 45-73 ms here.
FIRST_FIT_MS_ESTIMATE = 60.0
FIRST_FIT_BURST = 20.0
# Niceness of the refit worker thread: every agent's cycle comes before any refit.
REFIT_NICE = 5


@dataclass
class TickBucket:
    """A token bucket filled by run time: ``rate`` per second of run (``dt`` per tick), holding at
    most ``burst`` and full at the start. The caller spends what it uses."""

    rate: float
    burst: float
    dt: float
    left: float = field(init=False)
    tick: int = 0

    def __post_init__(self) -> None:
        self.left = self.burst

    def refill(self, tick: int) -> float:
        """What is left at ``tick``, after the run time since the last refill is earned."""
        self.left = min(self.burst, self.left + (tick - self.tick) * self.dt * self.rate)
        self.tick = tick
        return self.left
