"""Link faults of a run (scenario ``faults``), as pure functions of (seed, robot, tick).

The sending side applies them (the world drops senses, an agent drops or delays its gossip), and
because every draw is a function of the run's seed, the robot and the tick, a receiver can tell
in lockstep which messages will never come and does not wait for them: a faulty lockstep run is as
reproducible as a clean one.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np
from msgspec.structs import replace

from swarm.messages import Gossip, Sense
from swarm.recordings import recorded_at
from swarm.scenario import Byzantine, Faults, Scenario

SENSE_STREAM = 101
GOSSIP_STREAM = 102
REPLAY_LAG_TICKS = 20  # faults.byzantine.replay: how old the replayed gossip is


@functools.lru_cache(maxsize=65536)  # a lockstep agent asks again at every poll while it waits
def _lost(seed: int, stream: int, robot: int, tick: int, p: float) -> bool:
    if p <= 0.0:
        return False
    return bool(np.random.default_rng([seed, stream, robot, tick]).random() < p)


def sense_lost(f: Faults, seed: int, robot: int, tick: int) -> bool:
    """Whether robot ``robot``'s sense sample of ``tick`` is lost (never published)."""
    return _lost(seed, SENSE_STREAM, robot, tick, f.sense_drop)


def gossip_sent_at(f: Faults, seed: int, robot: int, tick: int,
                   lost: Callable[[int], bool] | None = None) -> int | None:
    """The tick of the gossip robot ``robot`` publishes at ``tick`` (``tick - gossip_delay_ticks``),
    or None: nothing that early, its sense of either tick lost (``lost(tick)``, default the fault
    model's draw), or that gossip dropped."""
    made = tick - f.gossip_delay_ticks
    lost = lost or (lambda t: sense_lost(f, seed, robot, t))
    if made < 0 or lost(tick) or lost(made):
        return None
    return None if _lost(seed, GOSSIP_STREAM, robot, made, f.gossip_drop) else made


def silent(sc: Scenario, robot: int, tick: int) -> bool:
    """Whether robot ``robot`` has no sense in ``tick``: lost by the fault model, or a played
    recording (``world.recording``) has no reading of it there. Nobody waits for what a silent
    robot would have sent."""
    return sense_lost(sc.faults, sc.seed, robot, tick) or not recorded_at(sc, f"r{robot}", tick)


def gossip_at(sc: Scenario, robot: int, tick: int) -> int | None:
    """:func:`gossip_sent_at` of a run, silent ticks included."""
    return gossip_sent_at(sc.faults, sc.seed, robot, tick, lambda t: silent(sc, robot, t))


def delivered_senses(senses: list[Sense], sc: Scenario, tick: int) -> list[Sense]:
    """The senses of a tick that ``faults.sense_drop`` leaves (the world never publishes the rest)."""
    return [m for m in senses if not sense_lost(sc.faults, sc.seed, int(m.robot[1:]), tick)]


def tampered(b: Byzantine, g: Gossip) -> Gossip:
    """A byzantine robot's gossip as it leaves: channel d0 and AP x shifted, or its channel withheld
    (SPEC-free test fault)."""
    if b.d0_offset_db == 0.0 and b.ap_offset_m == 0.0 and not b.withhold_channel:
        return g
    ap = {a: replace(e, x=round(e.x + b.ap_offset_m, 4)) for a, e in g.ap.items()}
    channel = None if g.channel is None or b.withhold_channel else {
        a: replace(c, d0=round(c.d0 + b.d0_offset_db, 3)) if c.d0 is not None else c for a, c in g.channel.items()}
    return replace(g, ap=ap, channel=channel)


def replayed(b: Byzantine, made: dict[int, Gossip], tick: int, seq: int) -> Gossip | None:
    """``faults.byzantine.replay``: the gossip made ``REPLAY_LAG_TICKS`` before ``tick`` again,
    under a fresh ``seq`` (what an attacker that recorded the robot's traffic would send)."""
    old = made.get(tick - REPLAY_LAG_TICKS) if b.replay else None
    return None if old is None else replace(tampered(b, old), seq=seq)
