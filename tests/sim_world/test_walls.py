"""Walls: exact attenuation of the signal that crosses them (grazing and end-point cases
defined in :mod:`sim_world.walls`), and robots that never pass through one."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from sim_world.core import WorldParams, initial_state, step
from sim_world.radio import Channel
from sim_world.walls import Walls
from swarm.errors import InputError
from swarm.scenario import parse_scenario

AP = (0.0, 0.0)


def _channel(walls: Walls) -> Channel:
    return Channel.make(0, AP, -20.0, 3.0, 2.0, 0.0, 2.0, False, 7, walls)


def _loss(walls: list[tuple[tuple[float, float], tuple[float, float], float]], robot: tuple[float, float]) -> float:
    """What the walls take off one robot's sample: the same draw with and without them."""
    P = np.array([robot])
    idx = np.array([0])
    return float(_channel(Walls.make([])).sample(P, 5, idx)[0] - _channel(Walls.make(walls)).sample(P, 5, idx)[0])


def test_one_wall_between_lowers_rssi_by_exactly_its_loss() -> None:
    assert _loss([((1.0, -1.0), (1.0, 1.0), 6.0)], (2.0, 0.3)) == 6.0
    assert _loss([((1.0, -1.0), (1.0, 1.0), 6.0)], (0.5, 0.3)) == 0.0  # the robot is before the wall
    assert _loss([((1.0, 0.5), (1.0, 1.0), 6.0)], (2.0, 0.3)) == 0.0  # the path passes beside it


def test_two_walls_take_off_the_sum() -> None:
    walls = [((1.0, -1.0), (1.0, 1.0), 6.0), ((1.5, -1.0), (1.5, 1.0), 3.5)]
    assert _loss(walls, (2.0, 0.2)) == pytest.approx(9.5, abs=1e-12)  # the sample: float sums
    assert Walls.make(walls).loss(np.array([[2.0, 0.2]]), AP)[0] == 9.5  # the loss itself: exact
    assert _loss(walls, (1.2, 0.2)) == 6.0


def test_grazing_along_a_wall_does_not_cross_it() -> None:
    # the AP-robot segment lies on the wall's line, overlapping it
    assert _loss([((0.5, 0.0), (1.5, 0.0), 6.0)], (2.0, 0.0)) == 0.0


def test_end_points_from_is_part_of_the_wall_to_is_not() -> None:
    # the path passes exactly through one end of the wall
    assert _loss([((1.0, 0.0), (1.0, 1.0), 6.0)], (2.0, 0.0)) == 6.0  # through ``from``
    assert _loss([((1.0, 1.0), (1.0, 0.0), 6.0)], (2.0, 0.0)) == 0.0  # through ``to``
    # a wall drawn in two pieces, or two walls meeting at a corner: crossed once where they meet
    pieces = [((1.0, -1.0), (1.0, 0.0), 6.0), ((1.0, 0.0), (1.0, 1.0), 6.0)]
    assert _loss(pieces, (2.0, 0.0)) == 6.0
    # an L corner, ``to`` of the first being ``from`` of the second: a path through the corner
    # point crosses the second (its ``from``) only
    corner = [((1.0, -1.0), (1.0, 1.0), 6.0), ((1.0, 1.0), (2.0, 1.0), 4.0)]
    assert _loss(corner, (2.0, 2.0)) == 4.0


def test_a_robot_on_the_wall_line_is_behind_it() -> None:
    assert _loss([((1.0, -1.0), (1.0, 1.0), 6.0)], (1.0, 0.0)) == 6.0


def test_crossed_is_vectorized_over_robots_and_walls() -> None:
    w = Walls.make([((1.0, -1.0), (1.0, 1.0), 6.0), ((-1.0, -1.0), (-1.0, 1.0), 2.0)])
    P = np.array([[2.0, 0.0], [-2.0, 0.0], [0.5, 0.5], [1.5, 5.0]])
    np.testing.assert_array_equal(w.crossed(P, AP), [[True, False], [False, True], [False, False], [False, False]])
    np.testing.assert_array_equal(w.loss(P, AP), [6.0, 2.0, 0.0, 0.0])


ROOMS = """
name: walls
seed: 3
robots: {count: 6, start: [[-1.2, -0.6, 0.0], [-1.2, 0.6, 1.0], [1.2, -0.6, 2.0], [1.2, 0.6, 3.0],
                           [0.4, 0.0, 0.5], [-0.4, 0.0, -0.5]]}
radio:
  walls:
    - {from: [0.0, -1.0], to: [0.0, -0.25], loss_db: 6.0}
    - {from: [0.0, 0.25], to: [0.0, 1.0], loss_db: 6.0}
    - {from: [-1.6, 0.0], to: [-0.8, 0.0], loss_db: 3.0}
    - {from: [0.8, 0.0], to: [1.6, 0.0], loss_db: 3.0}
    - {from: [0.6, 0.5], to: [1.0, 0.9], loss_db: 3.0}
"""


def test_robots_never_cross_a_wall_in_1500_ticks() -> None:
    p = WorldParams.from_scenario(parse_scenario(ROOMS))
    rng = np.random.default_rng(0)
    s = initial_state(p)
    r = p.diameter / 2
    moved_total = 0.0
    for _ in range(1500):
        cmd = np.column_stack([rng.uniform(-1, 1, 6), rng.uniform(-10, 10, 6)])
        nxt = step(s, cmd, p)
        for i in range(6):
            a, b = s.poses[i, :2], nxt.poses[i, :2]
            assert not p.walls.crossed(b[None], a).any()  # the step does not pass through a wall
            assert p.walls.distance(b).min() >= r - 1e-12  # and keeps a radius from every wall
        moved_total += float(np.hypot(*(nxt.poses[:, :2] - s.poses[:, :2]).T).sum())
        s = nxt
    assert moved_total > 10.0  # they did move (through the doorways too, or at least about)
    for a, b in itertools.combinations(range(6), 2):
        assert np.hypot(*(s.poses[a, :2] - s.poses[b, :2])) >= p.diameter - 1e-12


def test_a_start_inside_a_wall_is_refused() -> None:
    sc = parse_scenario(ROOMS.replace("[0.4, 0.0, 0.5]", "[0.0, -0.5, 0.5]"))
    with pytest.raises(InputError, match=r"robots.start.4"):
        WorldParams.from_scenario(sc)
