"""Which peers an agent trusts: evidence against each peer counted, suspects named once.

The checks themselves are pure (:mod:`agents.estimation.trust`); this keeps their outcomes. A peer
is named a suspect (``suspect_peers`` in the agent's stats and ``summary.json``) once a check has
failed ``NAME_AFTER[reason]`` times, and logged once when named. What each reason costs the peer
is the agent core's business: a rejected channel summary is left out of the prior every time it
fails, a replayed gossip is dropped, and a peer whose AP claim disagrees with its own map has its
Eq. 11 estimates widened to the arena (it may be anywhere), for as long as it is named.
"""

from __future__ import annotations

import logging
from collections import Counter

log = logging.getLogger("agent.trust")

# failures before a peer is named: a replay is never honest; the statistical checks need repeats
NAME_AFTER = {"replay": 1, "channel": 3, "ap_claim": 2}


class TrustBook:
    def __init__(self, robot: str) -> None:
        self.robot = robot
        self.failures: Counter[tuple[str, str]] = Counter()
        self.suspects: dict[str, str] = {}  # peer -> the reason it was first named for

    def fail(self, peer: str, reason: str, detail: str) -> None:
        self.failures[(peer, reason)] += 1
        if peer not in self.suspects and self.failures[(peer, reason)] >= NAME_AFTER[reason]:
            self.suspects[peer] = reason
            log.warning("%s: peer %s is a suspect (%s: %s, %d times)", self.robot, peer, reason, detail,
                        self.failures[(peer, reason)])

    def named(self, peer: str, reason: str | None = None) -> bool:
        return peer in self.suspects and (reason is None or self.failures[(peer, reason)] >= NAME_AFTER[reason])

    @property
    def failed(self) -> int:
        return sum(self.failures.values())
