"""Motion behaviours as pure functions of what the agent knows (its own frame only).

``random_walk`` (paper): random goal points reached with a unicycle position controller; goals
are drawn around the robot in its own frame (it does not know the arena's frame) and redrawn when
reached or when progress stalls (the world's safety filter stops a robot at a wall).
``source_seek`` (beyond the paper): goals on a small circle around the current AP estimate, so
that samples are taken close to the source, where the path-loss curve is most informative.
``explore`` (beyond the paper): goals chosen by :mod:`agents.explore` to shrink the AP posterior
most; this function only follows them and says when a new one is wanted.
``rendezvous`` (paper Sec. VI): toward the mean of the neighbours' HGP-RL estimated positions and
its own; stops only once every neighbour's 95 % region is within the meeting tolerance (a belief
that the others are near is not enough: while their estimates say near but their ellipses are
wide, the agent explores to sharpen them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from agents.estimation.relative import CHI2_95_2D
from swarm.frames import wrap_angle


@dataclass(frozen=True)
class MotionLimits:
    max_speed: float = 0.2
    max_turn: float = 3.6
    goal_tolerance: float = 0.05


@dataclass(frozen=True)
class WalkState:
    """Behaviour memory: current goal, ticks since drawn, best distance so far."""

    goal: tuple[float, float] | None = None
    age: int = 0
    best: float = math.inf
    stalled: int = 0
    converged: bool = False


def go_to(pose: tuple[float, float, float], goal: tuple[float, float], lim: MotionLimits,
          k_lin: float = 1.0, k_ang: float = 4.0) -> tuple[float, float]:
    """Unicycle position controller: ``(linear, angular)`` toward ``goal``."""
    x, y, th = pose
    dx, dy = goal[0] - x, goal[1] - y
    dist = math.hypot(dx, dy)
    if dist < lim.goal_tolerance:
        return 0.0, 0.0
    err = wrap_angle(math.atan2(dy, dx) - th)
    angular = max(-lim.max_turn, min(lim.max_turn, k_ang * err))
    linear = max(0.0, min(lim.max_speed, k_lin * dist)) * max(0.0, math.cos(err))
    return linear, angular


def _new_goal(pose: tuple[float, float, float], rng: np.random.Generator,
              reach: float) -> tuple[float, float]:
    ang = rng.uniform(-math.pi, math.pi)
    dist = rng.uniform(0.3, reach)
    return (pose[0] + dist * math.cos(ang), pose[1] + dist * math.sin(ang))


# ticks without getting closer to the goal (or, in the agent core, driving without moving): the
# way is blocked (a wall, another robot), give it up
STALL_TICKS = 30


def _advance(st: WalkState, pose: tuple[float, float, float], lim: MotionLimits,
             redraw: bool) -> tuple[WalkState, bool]:
    if st.goal is None or redraw:
        return st, True
    d = math.hypot(st.goal[0] - pose[0], st.goal[1] - pose[1])
    stalled = 0 if d < st.best - 0.01 else st.stalled + 1
    need = d < lim.goal_tolerance * 2 or stalled > STALL_TICKS or st.age > 400
    return replace(st, age=st.age + 1, best=min(st.best, d), stalled=stalled), need


def random_walk(st: WalkState, pose: tuple[float, float, float], rng: np.random.Generator,
                lim: MotionLimits, reach: float = 1.2) -> tuple[WalkState, float, float]:
    st, need = _advance(st, pose, lim, False)
    if need:
        st = WalkState(goal=_new_goal(pose, rng, reach))
    assert st.goal is not None
    return (st, *go_to(pose, st.goal, lim))


def source_seek(st: WalkState, pose: tuple[float, float, float], rng: np.random.Generator,
                lim: MotionLimits, ap: tuple[float, float, float] | None) -> tuple[WalkState, float, float]:
    if ap is None:
        return random_walk(st, pose, rng, lim)
    st, need = _advance(st, pose, lim, False)
    if need:
        radius = float(np.clip(math.sqrt(ap[2]) * 2.0, 0.15, 0.6))
        a = rng.uniform(-math.pi, math.pi)
        st = WalkState(goal=(ap[0] + radius * math.cos(a), ap[1] + radius * math.sin(a)))
    assert st.goal is not None
    return (st, *go_to(pose, st.goal, lim))


EXPLORE_REPLAN_TICKS = 90  # about 3 s at the paper's 30 Hz: a new goal at least this often


def explore(st: WalkState, pose: tuple[float, float, float], lim: MotionLimits,
            planned: tuple[float, float] | None) -> tuple[WalkState, float, float, bool]:
    """Follow the planner's goal; ``planned``: a goal just decided (None: keep the current one).
    Returns the state, the command and whether a new goal is wanted (reached, stalled or old)."""
    if planned is not None:
        st = WalkState(goal=planned)
    st, need = _advance(st, pose, lim, False)
    if st.goal is None:
        return st, 0.0, 0.0, True
    lin, ang = go_to(pose, st.goal, lim)
    return st, lin, ang, need or st.age >= EXPLORE_REPLAN_TICKS


MEET_TOLERANCE_M = 0.5  # robots have met when every neighbour's 95 % region lies within this of the robot


def meeting(neighbors: list[tuple[float, float, np.ndarray]], tolerance: float = MEET_TOLERANCE_M) -> str:
    """``far`` (a neighbour's estimate is beyond ``tolerance``), ``met`` (every neighbour's 95 %
    ellipse lies within ``tolerance`` of the robot: its major semi-axis added to its distance) or
    ``unsure`` (the estimates say near, their uncertainty does not)."""
    far, sure = False, True
    for x, y, cov in neighbors:
        d = math.hypot(x, y)
        far |= d >= tolerance
        sure &= d + math.sqrt(CHI2_95_2D * float(np.linalg.eigvalsh(cov)[-1])) <= tolerance
    return "far" if far else ("met" if sure else "unsure")


def rendezvous(st: WalkState, pose: tuple[float, float, float], rng: np.random.Generator,
               lim: MotionLimits, neighbors: list[tuple[float, float, np.ndarray]],
               tolerance: float = MEET_TOLERANCE_M) -> tuple[WalkState, float, float]:
    """Toward the mean of the neighbours' estimates and the own position; stop only when
    :func:`meeting` says ``met`` and that point is reached (a caller explores while it says
    ``unsure``). Neighbours are
    ``(x, y, 2x2 covariance)`` relative to the robot."""
    if not neighbors:
        return random_walk(st, pose, rng, lim, reach=0.5)
    pts = np.array([*[(pose[0] + x, pose[1] + y) for x, y, _ in neighbors], pose[:2]])
    mx, my = pts.mean(0)
    goal = (float(mx), float(my))
    near = replace(lim, goal_tolerance=tolerance / 6)
    if meeting(neighbors, tolerance) == "met":
        # met: close in on the common meeting point, then stand still there
        return replace(st, goal=goal, converged=True), *go_to(pose, goal, near)
    if math.hypot(mx - pose[0], my - pose[1]) < tolerance / 2:
        # the meeting point is here and a neighbour is not: robots whose estimates disagree
        # would each sit at its own meeting point and learn nothing more; head for the nearest
        # neighbour still far instead
        far = [(math.hypot(x, y), x, y) for x, y, _ in neighbors if math.hypot(x, y) >= tolerance]
        if far:
            _, x, y = min(far)
            goal = (pose[0] + x, pose[1] + y)
    lin, ang = go_to(pose, goal, near)
    return replace(st, goal=goal, converged=False), lin, ang
