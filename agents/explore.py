"""``explore``: goals chosen to shrink the robot's own AP posterior the most, in expectation.

A candidate goal is scored by the expected trace of the AP posterior covariance after the samples
the robot would take on its straight way there. Under the log-distance model (paper Eq. 12) a
sample at ``x`` tells about the AP position ``c`` through the gradient of its mean,
``g(x; c) = 10 eta / ln 10 * (x - c) / |x - c|^2``, so its Fisher information is
``g g^T / s^2`` (``s^2``: the residual's variance, kernel signal plus noise). With the Gaussian
posterior ``N(m, S)``:

    score(goal) = E_c[ trace((S^-1 + sum_x J(x; c))^-1) ],   J(x; c) = n_x g(x; c) g(x; c)^T / s^2,

the expectation over deterministic sigma points of ``c`` (the mean and 1.5 sigma along each
principal axis), ``n_x`` the samples taken in each stretch of the way, ``|x - c|`` floored at
``NEAR_FIELD_M``. Pure numpy, a few hundred
microseconds: :class:`agents.core.AgentCore` runs it in the refit worker every few seconds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
LN10 = math.log(10.0)
DIRECTIONS = 12  # candidate headings around the robot
REACHES = (0.5, 1.0)  # m: candidate distances
PATH_POINTS = 6  # stretches of the way to a candidate
SIGMA_SPREAD = 1.5  # sigma points at +-1.5 sd along the posterior's axes
# m: information closer than this to the AP counts as at this range. The log-distance model is at
# its least reliable in the near field (the 5 cm clip, antenna patterns), and the 1/r gradient
# there would park every robot on the AP, where its posterior grows overconfident (95 % coverage
# fell to 0.77 over 1800 ticks with a 5 cm floor) and it stops exploring.
NEAR_FIELD_M = 0.25
# A robot does not know where the arena's walls are in its own frame; it learns them by stalling.
# A candidate heading within BLOCKED_HALF_ANGLE of a way that stalled within BLOCKED_RADIUS_M of
# the robot is left out (a planner that keeps choosing the way into a wall parks the robot there).
BLOCKED_RADIUS_M = 0.3
BLOCKED_HALF_ANGLE = math.pi / 3
Blocked = tuple[float, float, float]  # (x, y, heading) of a stall, own frame


@dataclass(frozen=True)
class Belief:
    """What the planner needs of the AP posterior and the channel (own frame)."""

    mean: Array  # (2,)
    cov: Array  # (2, 2)
    eta: float  # path-loss exponent estimate
    residual_var: float  # dB^2 per sample: kernel signal + noise


def sigma_points(mean: Array, cov: Array) -> Array:
    """(5, 2): the mean and +-``SIGMA_SPREAD`` sd along each principal axis."""
    vals, vecs = np.linalg.eigh(0.5 * (cov + cov.T))
    axes = vecs * np.sqrt(np.maximum(vals, 0.0))  # columns: principal semi-axes
    return np.vstack([mean, mean + SIGMA_SPREAD * axes.T, mean - SIGMA_SPREAD * axes.T])


def candidates(pose: tuple[float, float, float]) -> Array:
    """(K, 2): goals on rings around the robot, the first heading straight ahead."""
    ang = pose[2] + np.arange(DIRECTIONS) * (2 * math.pi / DIRECTIONS)
    return np.vstack([np.column_stack([pose[0] + r * np.cos(ang), pose[1] + r * np.sin(ang)]) for r in REACHES])


def expected_trace(pose: tuple[float, float, float], goals: Array, b: Belief, step: float) -> Array:
    """(K,): the score of each goal (lower is better), ``step`` the distance between samples."""
    t = (np.arange(PATH_POINTS) + 0.5) / PATH_POINTS
    start = np.asarray(pose[:2], float)
    X = start[None, None, :] + t[None, :, None] * (goals[:, None, :] - start[None, None, :])  # (K, P, 2)
    n = np.hypot(*(goals - start).T) / PATH_POINTS / max(step, 1e-6)  # (K,) samples per stretch
    C = sigma_points(b.mean, b.cov)  # (S, 2)
    d = X[:, :, None, :] - C[None, None, :, :]  # (K, P, S, 2)
    r2 = np.maximum((d * d).sum(-1), NEAR_FIELD_M**2)
    g = (10.0 * b.eta / LN10) * d / r2[..., None]
    J = np.einsum("kpsi,kpsj->ksij", g, g) * (n[:, None, None, None] / b.residual_var)  # (K, S, 2, 2)
    info = np.linalg.inv(b.cov + 1e-9 * np.eye(2))[None, None] + J
    return np.trace(np.linalg.inv(info), axis1=-2, axis2=-1).mean(1)


def open_ways(pose: tuple[float, float, float], goals: Array, blocked: tuple[Blocked, ...]) -> Array:
    """(K,) bool: the goals whose heading from ``pose`` no nearby stall has blocked (all of them
    if every heading is blocked: better to try again than to stop)."""
    heading = np.arctan2(goals[:, 1] - pose[1], goals[:, 0] - pose[0])
    ok = np.ones(len(goals), bool)
    for x, y, h in blocked:
        if math.hypot(x - pose[0], y - pose[1]) <= BLOCKED_RADIUS_M:
            ok &= np.cos(heading - h) < math.cos(BLOCKED_HALF_ANGLE)
    return ok if ok.any() else np.ones(len(goals), bool)


def plan_goal(pose: tuple[float, float, float], b: Belief, step: float,
              blocked: tuple[Blocked, ...] = ()) -> tuple[float, float]:
    """The open candidate goal (:func:`open_ways`) with the lowest expected posterior trace
    (ties: the first)."""
    goals = candidates(pose)
    score = np.where(open_ways(pose, goals, blocked), expected_trace(pose, goals, b, step), np.inf)
    best = int(np.argmin(score))
    return float(goals[best, 0]), float(goals[best, 1])
