"""The world as pure functions of (state, commands, params), like Gymnasium's functional env.

``params = WorldParams.from_scenario(sc)`` is frozen; ``state = initial_state(params)``;
``state = step(state, commands, params)`` advances one tick; ``observe(state, params)`` gives
every robot's sensor readings. Per-sample noise is counter-based (:mod:`sim_world.noise`), so
no generator is threaded through and any schedule gives the same stream.

Robots are unicycles with the Robotarium's limits. A safety filter scales each robot's linear
velocity down (1, 3/4, ..., 0) until its next position stays inside the arena and at least one
diameter from every robot already moved this tick: rotation is always allowed, nobody teleports,
and a robot that cannot move safely stays put, which keeps the no-overlap invariant by induction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from sim_world.noise import COMPASS, DRIFT_DIST, DRIFT_TURN, normal
from sim_world.radio import Channel
from sim_world.walls import Walls
from swarm.errors import InputError
from swarm.frames import wrap_angle
from swarm.scenario import Scenario

Array = NDArray[np.float64]
MAX_TURN = 3.6  # rad/s, Robotarium
SCALES = (1.0, 0.75, 0.5, 0.25, 0.0)


@dataclass(frozen=True)
class WorldParams:
    seed: int
    dt: float
    x_bounds: tuple[float, float]
    y_bounds: tuple[float, float]
    max_speed: float
    max_turn: float
    diameter: float
    compass_std: float
    drift_std: float
    channels: tuple[Channel, ...]
    ap_ids: tuple[str, ...]
    robot_ids: tuple[str, ...]
    start: Array  # (N, 3) world-frame start poses
    walls: Walls

    @staticmethod
    def from_scenario(sc: Scenario) -> WorldParams:
        r = sc.radio
        walls = scenario_walls(sc)
        chans = tuple(Channel.make(i, ap.position, ap.rssi_d0, ap.path_loss_exponent,
                                   r.shadowing_std, r.shadowing_correlation, r.multipath_std,
                                   r.quantize, sc.seed, walls) for i, ap in enumerate(sc.access_points))
        start = start_poses(sc)
        return WorldParams(sc.seed, sc.dt, sc.arena.x, sc.arena.y, sc.robots.max_speed, MAX_TURN,
                           sc.robots.diameter, sc.sensors.compass_std, sc.sensors.odometry_drift_std,
                           chans, tuple(ap.id for ap in sc.access_points), tuple(sc.robots.ids), start, walls)


def scenario_walls(sc: Scenario) -> Walls:
    return Walls.make([(w.start, w.end, w.loss_db) for w in sc.radio.walls])


@dataclass(frozen=True)
class WorldState:
    tick: int
    poses: Array  # (N, 3) world frame
    odom: Array  # (N, 3) each robot's odometry in its own start frame


def start_poses(sc: Scenario) -> Array:
    """Seeded, non-overlapping start poses inside the arena (or the scenario's own list)."""
    n, dia = sc.robots.count, sc.robots.diameter
    walls = scenario_walls(sc)
    if isinstance(sc.robots.start, list):
        poses = np.array(sc.robots.start, dtype=float)
    else:
        rng = np.random.default_rng([sc.seed, 1])
        margin = dia
        pts: list[Array] = []
        tries = 0
        while len(pts) < n:
            tries += 1
            if tries > 100_000:
                raise InputError(f"robots.count: expected robots that fit the arena, got {n} "
                                 f"robots of {dia} m in {sc.arena.width} x {sc.arena.height} m")
            p = np.array([rng.uniform(sc.arena.x[0] + margin, sc.arena.x[1] - margin),
                          rng.uniform(sc.arena.y[0] + margin, sc.arena.y[1] - margin)])
            if all(np.hypot(*(p - q)) > 2.5 * dia for q in pts) and not (walls.distance(p) < dia).any():
                pts.append(p)
        heading_rng = np.random.default_rng([sc.seed, 3])
        if sc.robots.heading == "same":
            th = np.full(n, heading_rng.uniform(-math.pi, math.pi))
        else:
            th = heading_rng.uniform(-math.pi, math.pi, n)
        poses = np.column_stack([np.array(pts), th])
    d = np.hypot(*(poses[:, None, :2] - poses[None, :, :2]).transpose(2, 0, 1))
    d[np.diag_indices(n)] = np.inf
    if n > 1 and d.min() < dia:
        raise InputError(f"robots.start: expected poses at least {dia} m apart, got {d.min():.3f} m")
    for i, pose in enumerate(poses):
        if len(walls) and (gap := float(walls.distance(pose[:2]).min())) < dia / 2:
            raise InputError(f"robots.start.{i}: expected a pose at least {dia / 2} m (a radius) from every "
                             f"wall, got {gap:.3f} m")
    return poses


def initial_state(p: WorldParams) -> WorldState:
    return WorldState(0, p.start.copy(), np.zeros_like(p.start))


def clamp_commands(cmd: Array, p: WorldParams) -> Array:
    """Commands ``(N, 2)`` of (linear, angular) clamped to the robots' limits; NaN -> 0."""
    c = np.nan_to_num(np.asarray(cmd, dtype=float), nan=0.0, posinf=0.0, neginf=0.0)
    return np.column_stack([np.clip(c[:, 0], -p.max_speed, p.max_speed),
                            np.clip(c[:, 1], -p.max_turn, p.max_turn)])


def _safe(pos: Array, i: int, others: Array, p: WorldParams) -> bool:
    r = p.diameter / 2
    if not (p.x_bounds[0] + r <= pos[0] <= p.x_bounds[1] - r
            and p.y_bounds[0] + r <= pos[1] <= p.y_bounds[1] - r):
        return False
    if p.walls.blocks(others[i, :2], pos, r):  # a wall is a border too: no closer than a radius
        return False
    if len(others) == 0:
        return True
    mask = np.arange(len(others)) != i
    d = np.hypot(others[mask, 0] - pos[0], others[mask, 1] - pos[1])
    return bool((d >= p.diameter).all())


def step(s: WorldState, commands: Array, p: WorldParams) -> WorldState:
    """Advance one tick: clamp, safety-filter, integrate; odometry integrates the same motion
    in each robot's start frame, with multiplicative drift on distance and turn."""
    cmd = clamp_commands(commands, p)
    poses = s.poses.copy()
    odom = s.odom.copy()
    n = len(poses)
    idx = np.arange(n)
    e_d = p.drift_std * normal(p.seed, DRIFT_DIST, s.tick, idx) if p.drift_std else np.zeros(n)
    e_t = p.drift_std * normal(p.seed, DRIFT_TURN, s.tick, idx) if p.drift_std else np.zeros(n)
    for i in range(n):
        v, w = cmd[i]
        th = poses[i, 2]
        for scale in SCALES:
            nxt = poses[i, :2] + scale * v * p.dt * np.array([math.cos(th), math.sin(th)])
            if scale == 0.0 or _safe(nxt, i, poses, p):
                break
        ds = scale * v * p.dt
        dth = w * p.dt
        poses[i, :2] = nxt
        poses[i, 2] = wrap_angle(th + dth)
        ds_o, dth_o = ds * (1 + e_d[i]), dth * (1 + e_t[i])
        ot = odom[i, 2]
        odom[i, :2] += ds_o * np.array([math.cos(ot), math.sin(ot)])
        odom[i, 2] = wrap_angle(ot + dth_o)
    return replace(s, tick=s.tick + 1, poses=poses, odom=odom)


@dataclass(frozen=True)
class Observation:
    """One tick's sensor readings: odometry (N, 3), compass (N,), rssi (N, n_ap)."""

    odom: Array
    compass: Array
    rssi: Array


def observe(s: WorldState, p: WorldParams) -> Observation:
    n = len(s.poses)
    idx = np.arange(n)
    rssi = np.column_stack([ch.sample(s.poses[:, :2], s.tick, idx) for ch in p.channels])
    compass = s.poses[:, 2] + p.compass_std * normal(p.seed, COMPASS, s.tick, idx) \
        if p.compass_std else s.poses[:, 2].copy()
    compass = wrap_angle(compass)
    return Observation(s.odom.copy(), compass, rssi)


def in_start_frame(world_xy: Array, start: Array) -> Array:
    """``R(-theta_0) (p - p_0)`` for points (n, 2) and a start pose (3,): SPEC section 5."""
    c, sn = math.cos(start[2]), math.sin(start[2])
    d = np.asarray(world_xy, float) - start[:2]
    return np.column_stack([c * d[:, 0] + sn * d[:, 1], -sn * d[:, 0] + c * d[:, 1]])
