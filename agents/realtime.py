"""The real-time budgets of an agent, in one place (imported by the launcher, so nothing heavy here).

In lockstep none of these apply: every tick is estimated, gossiped and refitted on schedule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

# A refit's worker CPU spread over at least this many milliseconds per sample (split in the two
# accounts below: a 100 ms hyperparameter refit then at most every 50 samples, not every 10), so
# an agent whose machine's share is not known (``swarm agent`` on a robot) stays small; ``swarm
# run`` gives each agent its share of the machine instead (1.0 ms cost 3 robots at 30 Hz 1.39x
# lockstep's RMSE with both residual models, RESULTS 15).
REALTIME_REFIT_MS_PER_SAMPLE = 4.0
# ... and that share, at most this: the most a real-time schedule asks for (a job per
# ``posterior_every`` samples, hyperparameters at REALTIME_HYPER_GROWTH) is a few ms a sample on
# average but a 60-180 ms first fit at sample 10. Capped at REALTIME_REFIT_MS_PER_SAMPLE, 3 robots
# at 30 Hz (a 13 ms share) waited until sample 55-89 for their second hyperparameter refit, later
# when the machine was slow, and spread 0.33-0.81 m where lockstep gives 0.70 (RESULTS 0, sessions 32-33).
MACHINE_REFIT_MS_MAX = 16.0
# Peers' gossips an agent takes in per second, at most: each agent gossips every k-th tick
# (staggered by robot). Gossip traffic grows as N^2; a pose k ticks old is off by at most
# k * max_speed * dt.
GOSSIP_BUDGET_PER_S = 100.0
# ... and what all the agents of one machine take in per second and core, in all (``swarm run``):
# each gossip costs its receiver the router's forwarding, zenoh's rx thread, decoding and Eq. 11.
# At 50 robots and 10 Hz on two cores, 100 a second each (4,900 a second in all) cost 2.5-2.8 ms
# of CPU per agent-tick, 50 a second each 2.3 (RESULTS 0, "Session 28"); up to 25 robots this
# leaves the per-agent budget alone.
GOSSIP_BUDGET_PER_CORE_S = 1250.0
# Real time on one machine: the agents' refits get what the machine has left after their cycles
# (an estimated CYCLE_MS_ESTIMATE of CPU per agent-tick, RESULTS 15: 1.7-2.4 ms at 3-50 robots),
# up to REFIT_BUSY_TARGET of the cores in all, and never less than REFIT_MIN_SHARE of them
REFIT_BUSY_TARGET = 0.7
REFIT_MIN_SHARE = 0.05
CYCLE_MS_ESTIMATE = 2.5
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
# time each agent's first refit of an AP waits a seed-dependent part of ``first_fit_spread``
# samples. ``swarm run`` spreads the swarm's first refits (FIRST_FIT_MS_ESTIMATE each: a first
# refit's worker CPU, 45-73 ms here) over the time the cores' idle part takes to pay for them
# (``Budgets.for_machine``): 40 samples at 50 robots and 10 Hz on two cores. Spread over 10
# samples (at 20x the steady refit rate, the rule until session 28) the 50 first fits asked for
# 1.5 cores on top of the cycles' 1.3 and the world's clock overran 2-5 % of its ticks, all of
# them in ticks 14-22 (RESULTS 0, "Session 28").
FIRST_FIT_MS_ESTIMATE = 60.0
# Niceness of the refit worker thread: every agent's cycle comes before any refit.
REFIT_NICE = 5


@dataclass(frozen=True)
class Budgets:
    """What one real-time agent may spend: refit worker CPU per sample (ms), peers' gossips taken
    in per second, and the samples its first refit is spread over. The defaults are an agent
    alone on its machine; ``for_machine`` is its share when ``robots`` agents share ``cores``."""

    refit_ms_per_sample: float = REALTIME_REFIT_MS_PER_SAMPLE
    gossip_per_s: float = GOSSIP_BUDGET_PER_S
    first_fit_spread: int = 1

    @classmethod
    def for_machine(cls, robots: int, rate_hz: float, cores: int) -> Budgets:
        """On 2 cores: refits 13 ms a sample at 3 robots and 30 Hz, 2.2 ms at 10, 0.3 ms at 50 and
        10 Hz; gossip 100 a second up to 25 robots, 50 at 50; first refits spread over 4, 15 and
        40 samples."""
        cycles = robots * rate_hz * CYCLE_MS_ESTIMATE  # ms of CPU a second
        floor = REFIT_MIN_SHARE * cores * 1e3
        refit_left = max(REFIT_BUSY_TARGET * cores * 1e3 - cycles, floor)
        idle = max(cores * 1e3 - cycles, floor)  # a burst may fill the cores for a moment
        return cls(refit_ms_per_sample=min(MACHINE_REFIT_MS_MAX, refit_left / robots / rate_hz),
                   gossip_per_s=min(GOSSIP_BUDGET_PER_S, GOSSIP_BUDGET_PER_CORE_S * cores / robots),
                   first_fit_spread=max(1, math.ceil(robots * FIRST_FIT_MS_ESTIMATE * rate_hz / idle)))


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
