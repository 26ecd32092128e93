"""A played recording as the world: per tick, the recorded senses and the truth.

Pure, like :mod:`sim_world.core`: ``RecordedWorld.make(sc)`` reads what the scenario's
``world.recording`` names; ``state(tick)`` is the world state of a tick (each robot's latest
odometry at or before it, its world pose = its start composed with that odometry when the starts
are known); ``senses(tick)`` the sense messages of the robots with readings in that tick. Robots
do not steer: commands are ignored.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_world.core import WorldParams, WorldState
from swarm.frames import frame_to_world, wrap_angle
from swarm.messages import Point, Pose, Sense, Truth
from swarm.recordings import TickSense, load_recorded, recorded_starts, runtime_ids
from swarm.scenario import Scenario

Array = NDArray[np.float64]


def sense_message(ts: TickSense, rid: str) -> Sense:
    """A recorded tick as the world's ``sense``; without a compass the start frames share the
    common axes (SPEC section 6), so the heading in the common reference is the odometry's."""
    x, y, th = ts.pose
    compass = ts.compass if ts.compass is not None else th
    return Sense(v=1, robot=rid, tick=ts.tick, t=ts.t, odom=Pose(x=x, y=y, theta=th), compass=compass,
                 rssi=dict(ts.rssi))


@dataclass(frozen=True)
class RecordedWorld:
    robot_ids: tuple[str, ...]
    by_tick: dict[int, tuple[Sense, ...]]
    odom: Array  # (ticks, N, 3): each robot's latest odometry at or before the tick
    starts: Array | None  # (N, 3) world-frame starts, None when unknown

    @staticmethod
    def make(sc: Scenario) -> RecordedWorld:
        rec = load_recorded(sc)
        ids = runtime_ids(rec.robots)
        index = {rid: k for k, rid in enumerate(ids.values())}
        by_tick: dict[int, list[Sense]] = {}
        odom = np.zeros((sc.ticks, len(ids), 3))
        for ts in rec.senses(sc.dt):
            by_tick.setdefault(ts.tick, []).append(sense_message(ts, ids[ts.robot]))
            odom[ts.tick:, index[ids[ts.robot]]] = ts.pose  # held until the next reading
        frames = recorded_starts(sc)
        starts = np.array([frames[rid] for rid in ids.values()]) if frames is not None else None
        return RecordedWorld(tuple(ids.values()), {t: tuple(v) for t, v in by_tick.items()}, odom, starts)

    def state(self, tick: int) -> WorldState:
        od = self.odom[tick]
        if self.starts is None:
            return WorldState(tick, np.full_like(od, np.nan), od.copy())
        poses = np.array([[*frame_to_world(s, o[:2]), wrap_angle(s[2] + o[2])] for s, o in zip(self.starts, od,
                                                                                               strict=True)])
        return WorldState(tick, poses, od.copy())

    def senses(self, tick: int) -> list[Sense]:
        return list(self.by_tick.get(tick, ()))


def recorded_truth(s: WorldState, p: WorldParams, known_aps: bool) -> Truth:
    """The truth of a recorded tick: robots only when their starts are known, APs only when their
    positions are."""
    robots = {} if np.isnan(s.poses).any() else {
        rid: Pose(x=float(s.poses[i, 0]), y=float(s.poses[i, 1]), theta=float(s.poses[i, 2]))
        for i, rid in enumerate(p.robot_ids)}
    aps = {ap: Point(x=ch.position[0], y=ch.position[1]) for ap, ch in zip(p.ap_ids, p.channels, strict=True)} \
        if known_aps else {}
    return Truth(v=1, tick=s.tick, t=round(s.tick * p.dt, 9), robots=robots, access_points=aps)
