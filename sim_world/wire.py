"""Converters between the pure world core and wire messages, and the command book.

Pure (no zenoh): the world process and the in-process lockstep simulation
(:mod:`swarm.experiments.offline`) share them, so both see exactly the same messages.
"""

from __future__ import annotations

import logging

import numpy as np

from sim_world.core import WorldParams, WorldState, observe
from swarm.messages import Cmd, Point, Pose, Sense, Truth

log = logging.getLogger("world")
ABSURD_FACTOR = 10.0  # a command beyond 10x the limits is an error, not something to clamp


def sense_messages(s: WorldState, p: WorldParams) -> list[Sense]:
    obs = observe(s, p)
    t = round(s.tick * p.dt, 9)
    return [Sense(v=1, robot=rid, tick=s.tick, t=t,
                  odom=Pose(x=float(obs.odom[i, 0]), y=float(obs.odom[i, 1]), theta=float(obs.odom[i, 2])),
                  compass=float(obs.compass[i]),
                  rssi={ap: float(obs.rssi[i, a]) for a, ap in enumerate(p.ap_ids)})
            for i, rid in enumerate(p.robot_ids)]


def truth_message(s: WorldState, p: WorldParams) -> Truth:
    return Truth(v=1, tick=s.tick, t=round(s.tick * p.dt, 9),
                 robots={rid: Pose(x=float(s.poses[i, 0]), y=float(s.poses[i, 1]), theta=float(s.poses[i, 2]))
                         for i, rid in enumerate(p.robot_ids)},
                 access_points={ap: Point(x=ch.position[0], y=ch.position[1])
                                for ap, ch in zip(p.ap_ids, p.channels, strict=True)})


class CommandBook:
    """Validated commands of the current tick; rejects stale, unknown and absurd ones."""

    def __init__(self, p: WorldParams) -> None:
        self.p = p
        self.index = {rid: i for i, rid in enumerate(p.robot_ids)}
        self.cmds = np.zeros((len(p.robot_ids), 2))
        self.have: set[str] = set()
        self.rejected = 0
        self.duplicates = 0
        self.tick = 0

    def reset(self, tick: int, keep_latest: bool) -> None:
        self.tick = tick
        self.have = set()
        if not keep_latest:
            self.cmds[:] = 0.0

    def offer(self, c: Cmd, lockstep: bool) -> bool:
        if c.robot not in self.index:
            log.warning("cmd from unknown robot %s rejected", c.robot)
            self.rejected += 1
            return False
        if (lockstep and c.tick != self.tick) or (not lockstep and c.tick > self.tick):
            if lockstep and c.tick < self.tick:  # a re-send of an old tick: benign, not hostile
                self.duplicates += 1
                return False
            log.warning("cmd %s tick %d rejected (world at %d)", c.robot, c.tick, self.tick)
            self.rejected += 1
            return False
        if abs(c.linear) > ABSURD_FACTOR * self.p.max_speed or abs(c.angular) > ABSURD_FACTOR * self.p.max_turn:
            log.warning("cmd %s out of range (%.3g, %.3g) rejected", c.robot, c.linear, c.angular)
            self.rejected += 1
            return False
        self.cmds[self.index[c.robot]] = (c.linear, c.angular)
        self.have.add(c.robot)
        return True
