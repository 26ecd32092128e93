"""``explore``: the information the planner counts, its choice, and a deterministic lockstep core."""

from __future__ import annotations

import math

import numpy as np

from agents.core import AgentCore
from agents.explore import (
    BLOCKED_HALF_ANGLE,
    BLOCKED_RADIUS_M,
    LN10,
    Belief,
    candidates,
    expected_trace,
    open_ways,
    plan_goal,
    sigma_points,
)
from tests.agents.test_core import _scenario, _sense

B = Belief(mean=np.array([1.0, 0.5]), cov=np.array([[0.30, 0.05], [0.05, 0.10]]), eta=3.0, residual_var=8.0)


def _mean_rssi(x: np.ndarray, c: np.ndarray, eta: float = 3.0) -> float:
    return -20.0 - 10.0 * eta * math.log10(math.hypot(*(x - c)))


def test_information_uses_the_gradient_of_the_log_distance_mean() -> None:
    """The planner's g(x; c) against a finite difference of Eq. 12's mean in c."""
    x, c, h = np.array([0.2, -0.3]), np.array([1.0, 0.5]), 1e-6
    fd = np.array([(_mean_rssi(x, c + h * e) - _mean_rssi(x, c - h * e)) / (2 * h) for e in np.eye(2)])
    g = (10.0 * 3.0 / LN10) * (x - c) / float(np.sum((x - c) ** 2))
    np.testing.assert_allclose(g, fd, rtol=1e-6)
    # one candidate, one stretch: the score is the trace of the posterior after that information
    pose = (0.0, 0.0, 0.0)
    goal = np.array([[0.4, -0.6]])
    score = expected_trace(pose, goal, B, step=1.0)[0]
    assert 0.0 < score < np.trace(B.cov)


def _brute_score(pose: tuple[float, float, float], goal: np.ndarray, step: float) -> float:
    """The same expectation, one sigma point and one stretch at a time."""
    from agents.explore import NEAR_FIELD_M, PATH_POINTS

    start = np.array(pose[:2])
    n = math.hypot(*(goal - start)) / PATH_POINTS / step
    total = 0.0
    pts = sigma_points(B.mean, B.cov)
    for c in pts:
        info = np.linalg.inv(B.cov)
        for k in range(PATH_POINTS):
            x = start + (k + 0.5) / PATH_POINTS * (goal - start)
            d = x - c
            g = (10.0 * B.eta / LN10) * d / max(float(d @ d), NEAR_FIELD_M**2)
            info = info + n * np.outer(g, g) / B.residual_var
        total += float(np.trace(np.linalg.inv(info)))
    return total / len(pts)


def test_vectorized_score_equals_the_brute_force_one_and_the_best_is_chosen() -> None:
    pose = (0.1, -0.2, 0.7)
    goals = candidates(pose)
    scores = expected_trace(pose, goals, B, step=0.0066)
    brute = np.array([_brute_score(pose, g, 0.0066) for g in goals])
    np.testing.assert_allclose(scores, brute, rtol=1e-7)
    assert plan_goal(pose, B, 0.0066) == tuple(goals[int(np.argmin(brute))])


def test_a_sharper_posterior_needs_the_way_less() -> None:
    tight = Belief(B.mean, B.cov / 100.0, B.eta, B.residual_var)
    pose = (0.0, 0.0, 0.0)
    g = candidates(pose)
    gain = np.trace(B.cov) - expected_trace(pose, g, B, 0.0066)
    gain_tight = np.trace(tight.cov) - expected_trace(pose, g, tight, 0.0066)
    assert (gain_tight < gain).all()


def test_a_way_that_stalled_nearby_is_not_chosen_again_and_far_stalls_do_not_count() -> None:
    """A robot at a wall whose belief pulls it through the wall: after one stall that way the
    planner picks another heading (a planner without the memory parked a rendezvous robot
    against the arena's wall for 400 ticks)."""
    pose = (0.0, 0.0, 0.0)
    goals = candidates(pose)
    best = np.array(plan_goal(pose, B, 0.0066))
    heading = math.atan2(best[1], best[0])
    stall = (0.05, 0.0, heading)  # within BLOCKED_RADIUS_M
    other = np.array(plan_goal(pose, B, 0.0066, (stall,)))
    turn = math.atan2(other[1], other[0]) - heading
    assert math.cos(turn) < math.cos(BLOCKED_HALF_ANGLE)
    # the chosen goal is the best of the open ones
    ok = open_ways(pose, goals, (stall,))
    scores = expected_trace(pose, goals, B, 0.0066)
    assert tuple(other) == tuple(goals[ok][int(np.argmin(scores[ok]))])
    far = (BLOCKED_RADIUS_M + 0.5, 0.0, heading)
    assert plan_goal(pose, B, 0.0066, (far,)) == tuple(best)
    # every heading blocked: try them all again rather than stop
    around = tuple((0.0, 0.0, a) for a in np.linspace(-math.pi, math.pi, 7))
    assert open_ways(pose, goals, around).all()


# the planner sets new goals at ticks 93, 97 and 141 of this walk: each compared on both paths
EXPLORE_TICKS = 150


def test_explore_in_lockstep_gives_the_same_commands_with_or_without_the_worker() -> None:
    """The planner on the refit worker and inline: the same commands and goals, tick by tick
    (inline twice would only repeat the same computation)."""
    def run(bg: bool) -> tuple[list[tuple[float, float]], list[object]]:
        core = AgentCore("r0", _scenario("agent.behavior=explore"), background=bg)
        rng = np.random.default_rng(3)
        cmds, goals = [], []
        for k in range(EXPLORE_TICKS):
            core.on_sense(_sense(k, rng))
            _, cmd = core.finish(k)
            cmds.append((cmd.linear, cmd.angular))
            goals.append(core.walk.goal)
        core.close()
        return cmds, goals

    ref = run(False)
    assert run(True) == ref
    planned = {g for g in ref[1][60:] if g is not None}
    assert len(planned) >= 3  # the planner was asked again and again, and its goals were taken
