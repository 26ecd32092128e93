"""World physics, radio channel, sensor frames and determinism."""

from __future__ import annotations

import itertools

import numpy as np

from sim_world.core import WorldParams, clamp_commands, in_start_frame, initial_state, observe, step
from sim_world.radio import Channel
from swarm.scenario import parse_scenario


def _world(extra: str = "") -> WorldParams:
    return WorldParams.from_scenario(parse_scenario("name: t\nrobots: {count: 6}\n" + extra))


def _rollout(p: WorldParams, ticks: int, seed: int = 0):
    rng = np.random.default_rng(seed)
    s = initial_state(p)
    states, obs = [s], [observe(s, p)]
    for _ in range(ticks):
        cmd = np.column_stack([rng.uniform(-1, 1, len(p.robot_ids)), rng.uniform(-10, 10, len(p.robot_ids))])
        s = step(s, cmd, p)
        states.append(s)
        obs.append(observe(s, p))
    return states, obs


def test_bounds_speed_and_no_overlap_over_long_runs() -> None:
    p = _world()
    states, _ = _rollout(p, 1500)
    r = p.diameter / 2
    for a, b in itertools.pairwise(states):
        xy = b.poses[:, :2]
        assert (xy[:, 0] >= p.x_bounds[0] + r - 1e-12).all() and (xy[:, 0] <= p.x_bounds[1] - r + 1e-12).all()
        assert (xy[:, 1] >= p.y_bounds[0] + r - 1e-12).all() and (xy[:, 1] <= p.y_bounds[1] - r + 1e-12).all()
        moved = np.hypot(*(b.poses[:, :2] - a.poses[:, :2]).T)
        assert (moved <= p.max_speed * p.dt + 1e-12).all()
        d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
        d[np.diag_indices(len(xy))] = np.inf
        assert d.min() >= p.diameter - 1e-12


def test_commands_clamped() -> None:
    p = _world()
    c = clamp_commands(np.array([[5.0, -50.0], [np.nan, 1.0]] + [[0, 0]] * 4), p)
    assert c[0, 0] == p.max_speed and c[0, 1] == -p.max_turn and c[1, 0] == 0.0


def test_odometry_is_truth_in_start_frame_without_drift() -> None:
    p = _world()
    states, obs = _rollout(p, 300)
    for s, o in zip(states, obs, strict=True):
        for i in range(len(p.robot_ids)):
            np.testing.assert_allclose(o.odom[i, :2], in_start_frame(s.poses[i:i + 1, :2], p.start[i])[0], atol=1e-9)
            dth = (o.odom[i, 2] - (s.poses[i, 2] - p.start[i, 2]) + np.pi) % (2 * np.pi) - np.pi
            assert abs(dth) < 1e-9


def test_relative_truth_formula() -> None:
    p = _world()
    states, obs = _rollout(p, 50)
    s = states[-1]
    # p_i^j = R(-theta_i(0)) (p_j - p_i(0)); then p_i^AP + R_i^j (p_j^j - p_j^AP) reproduces it
    ap = np.array(p.channels[0].position)
    for i in range(3):
        for j in range(3):
            a_i = in_start_frame(ap[None], p.start[i])[0]
            a_j = in_start_frame(ap[None], p.start[j])[0]
            phi = p.start[j, 2] - p.start[i, 2]
            R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
            est = a_i + R @ (obs[-1].odom[j, :2] - a_j)
            np.testing.assert_allclose(est, in_start_frame(s.poses[j:j + 1, :2], p.start[i])[0], atol=1e-9)


def test_drift_makes_odometry_differ() -> None:
    p = _world("sensors: {odometry_drift_std: 0.05, compass_std: 0.1}\n")
    states, obs = _rollout(p, 200)
    truth = in_start_frame(states[-1].poses[:1, :2], p.start[0])[0]
    assert np.hypot(*(obs[-1].odom[0, :2] - truth)) > 1e-4
    assert np.abs(obs[-1].compass - states[-1].poses[:, 2]).max() > 1e-3


def _channel(**kw) -> Channel:
    args = {"index": 0, "position": (0.0, 0.0), "rssi_d0": -20.0, "eta": 3.0, "shadowing_std": 2.0,
            "correlation": 0.0, "multipath_std": 2.0, "quantize": False, "seed": 7}
    args.update(kw)
    return Channel.make(**args)


def test_least_squares_recovers_eta_and_rssi_d0() -> None:
    ch = _channel()
    rng = np.random.default_rng(0)
    P = rng.uniform(-3, 3, (4000, 2))
    y = ch.sample(P, 0, np.arange(len(P)))
    d = np.maximum(np.hypot(*P.T), 0.05)
    G = np.column_stack([np.ones(len(P)), -10 * np.log10(d)])
    (a, eta), *_ = np.linalg.lstsq(G, y, rcond=None)
    assert abs(eta - 3.0) < 0.1 and abs(a + 20.0) < 0.5


def test_shadowing_correlation_matches_configured_distance() -> None:
    dc = 0.5
    ch = _channel(correlation=dc, multipath_std=0.0)
    rng = np.random.default_rng(1)
    A = rng.uniform(-20, 20, (6000, 2))
    for lag in (0.25, 0.5, 1.0):
        ang = rng.uniform(0, 2 * np.pi, len(A))
        B = A + lag * np.column_stack([np.cos(ang), np.sin(ang)])
        sa, sb = ch.shadowing(A), ch.shadowing(B)
        rho = np.corrcoef(sa, sb)[0, 1]
        assert abs(rho - np.exp(-lag / dc)) < 0.08, (lag, rho)
    assert abs(ch.shadowing(A).std() - 2.0) < 0.2


def test_same_place_same_shadowing_and_quantized_whole_dbm() -> None:
    for corr in (0.0, 0.3):
        ch = _channel(correlation=corr, multipath_std=0.0)
        P = np.array([[0.3, 0.4], [1.0, -1.0]])
        np.testing.assert_array_equal(ch.shadowing(P), ch.shadowing(P.copy()))
    q = _channel(quantize=True).sample(np.random.default_rng(2).uniform(-2, 2, (100, 2)), 3, np.arange(100))
    np.testing.assert_array_equal(q, np.round(q))


def test_determinism_bit_identical_streams() -> None:
    p1, p2 = _world(), _world()
    _, o1 = _rollout(p1, 100, seed=5)
    _, o2 = _rollout(p2, 100, seed=5)
    for a, b in zip(o1, o2, strict=True):
        assert a.rssi.tobytes() == b.rssi.tobytes() and a.odom.tobytes() == b.odom.tobytes()
    # a robot's readings do not depend on how many others are simulated or their order
    p = _world()
    s = initial_state(p)
    full = observe(s, p).rssi[:, 0]
    ch = p.channels[0]
    alone = ch.sample(s.poses[2:3, :2], 0, np.array([2]))
    assert full[2] == alone[0]
