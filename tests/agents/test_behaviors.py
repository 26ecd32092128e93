"""Behaviours: the pure controllers, and whole runs through the in-process lockstep simulation.

The run tests use :func:`swarm.experiments.offline.simulate`, where agents receive only ``sense`` and peers'
``gossip`` (never truth), exactly as in the distributed runtime (a test in ``tests/swarm`` checks
the two give identical estimates).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from agents.behaviors import MEET_TOLERANCE_M, MotionLimits, WalkState, go_to, meeting, random_walk, rendezvous
from swarm.experiments.offline import simulate
from swarm.messages import Truth
from swarm.scenario import load_scenario
from tests.conftest import SCENARIOS


def _unicycle(pose: tuple[float, float, float], lin: float, ang: float, dt: float = 0.033) -> tuple[float, float, float]:
    x, y, th = pose
    return (x + lin * math.cos(th) * dt, y + lin * math.sin(th) * dt, th + ang * dt)


def test_go_to_reaches_the_goal_within_limits() -> None:
    lim = MotionLimits()
    pose = (0.0, 0.0, math.pi)  # facing away from the goal
    for _ in range(400):
        lin, ang = go_to(pose, (0.8, 0.5), lim)
        assert 0.0 <= lin <= lim.max_speed and abs(ang) <= lim.max_turn
        pose = _unicycle(pose, lin, ang)
    assert math.dist(pose[:2], (0.8, 0.5)) < lim.goal_tolerance


def test_random_walk_redraws_a_goal_when_stalled() -> None:
    lim = MotionLimits()
    rng = np.random.default_rng(0)
    st, *_ = random_walk(WalkState(), (0.0, 0.0, 0.0), rng, lim)
    first = st.goal
    for _ in range(40):  # a wall holds the robot in place: progress stalls
        st, *_ = random_walk(st, (0.0, 0.0, 0.0), rng, lim)
    assert st.goal != first


def test_rendezvous_stops_only_when_every_95_region_is_within_tolerance() -> None:
    lim = MotionLimits()
    sharp, wide = 0.01**2 * np.eye(2), 0.3**2 * np.eye(2)
    near = [(0.1, 0.05, sharp), (-0.1, 0.1, sharp)]
    assert meeting(near) == "met"
    st, lin, ang = rendezvous(WalkState(), (0.0, 0.0, 0.0), np.random.default_rng(0), lim, near)
    assert st.converged and (lin, ang) == (0.0, 0.0)
    # the same estimates with wide ellipses: a belief of having met, not knowledge
    assert meeting([(0.1, 0.05, sharp), (-0.1, 0.1, wide)]) == "unsure"
    st, *_ = rendezvous(WalkState(), (0.0, 0.0, 0.0), np.random.default_rng(0), lim, [(0.1, 0.05, wide)])
    assert not st.converged
    # 0.45 m away with a 0.05 m major semi-axis... 2.45 x 0.05 = 0.12: 0.57 > 0.5, not met yet
    assert meeting([(0.45, 0.0, 0.05**2 * np.eye(2))]) == "unsure"
    far = [(1.0, 0.0, sharp), (1.0, 0.2, sharp)]
    assert meeting(far) == "far"
    st, lin, _ = rendezvous(WalkState(), (0.0, 0.0, 0.0), np.random.default_rng(0), lim, far)
    assert not st.converged and lin > 0 and st.goal == pytest.approx((2 / 3, 0.2 / 3))


def test_rendezvous_at_its_meeting_point_with_a_neighbour_far_heads_for_that_neighbour() -> None:
    """Neighbours estimated on either side: the mean is here, but one of them is not. Robots whose
    estimates disagree would each sit at their own meeting point and learn nothing more
    (rendezvous_close seed 9 sat 0.7 m apart for 300 ticks)."""
    lim = MotionLimits()
    sharp = 0.01**2 * np.eye(2)
    either_side = [(0.6, 0.0, sharp), (-0.9, 0.3, sharp)]
    assert meeting(either_side) == "far"
    st, lin, _ = rendezvous(WalkState(), (0.0, 0.0, 0.0), np.random.default_rng(0), lim, either_side)
    assert not st.converged and st.goal == pytest.approx((0.6, 0.0)) and lin > 0


def _spread(t: Truth) -> float:
    return max(math.dist((a.x, a.y), (b.x, b.y)) for a, b in itertools.combinations(t.robots.values(), 2))


def test_rendezvous_meets_using_only_hgp_rl_estimates() -> None:
    """Corner seed 1: the robots met (0.18 m apart at tick 500), and one closing in on the meeting
    point pushed against a neighbour standing on it, took that for a blocked way and explored:
    0.53 m apart at the end. A met robot blocked on its way in stands still."""
    sc = load_scenario(SCENARIOS / "rendezvous.yaml", ["seed=1"])
    run = simulate(sc)
    first, last = _spread(run.truth[0]), _spread(run.truth[-1])
    assert first > 2.5
    assert last < MEET_TOLERANCE_M and last < 0.25 * first, (first, last)
    assert run.rejected_cmds == 0


@pytest.mark.timeout(300)
def test_rendezvous_from_close_starts_gets_past_a_robot_in_the_way() -> None:
    """rendezvous_close seed 9: two robots heading for each other's estimates pushed against each
    other for 400 ticks (final spread 0.78 m of 1.62); a robot blocked on its way explores."""
    sc = load_scenario(SCENARIOS / "rendezvous_close.yaml", ["seed=9"])
    run = simulate(sc)
    first, last = _spread(run.truth[0]), _spread(run.truth[-1])
    assert last <= 0.35 * first, (first, last)


def _ap_errors(sc_sets: list[str]) -> list[float]:
    sc = load_scenario(SCENARIOS / "paper_3robots.yaml", sc_sets)
    run = simulate(sc)
    start = run.truth[0].robots
    errs = []
    for e in run.estimates[-len(start):]:
        s = start[e.robot]
        c, si = math.cos(s.theta), math.sin(s.theta)
        truth = (c * (0.0 - s.x) + si * (0.0 - s.y), -si * (0.0 - s.x) + c * (0.0 - s.y))
        errs.append(math.dist((e.ap["ap0"].x, e.ap["ap0"].y), truth))
    return errs


def test_source_seek_finds_the_ap_better_than_a_random_walk() -> None:
    walk = _ap_errors([])
    seek = _ap_errors(["agent.behavior=source_seek"])
    assert np.mean(seek) < 0.75 * np.mean(walk), (seek, walk)
    assert max(seek) < 0.6
