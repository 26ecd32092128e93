"""Frames and angles, defined once (SPEC section 5): a robot's own frame has its origin at the
robot's start pose and its x axis along its start heading."""

from __future__ import annotations

import math
from typing import overload

import numpy as np
from numpy.typing import ArrayLike, NDArray

Pose = tuple[float, float, float] | np.ndarray


@overload
def wrap_angle(a: float) -> float: ...
@overload
def wrap_angle(a: NDArray[np.float64]) -> NDArray[np.float64]: ...
def wrap_angle(a: float | NDArray[np.float64]) -> float | NDArray[np.float64]:
    """Angle(s) in [-pi, pi)."""
    return (a + np.pi) % (2 * np.pi) - np.pi


def to_frame(start: Pose, x: float, y: float) -> tuple[float, float]:
    """World point ``(x, y)`` in the frame of a robot that started at ``start``:
    ``R(-theta_0) (p - p_0)``."""
    c, s = math.cos(start[2]), math.sin(start[2])
    dx, dy = x - start[0], y - start[1]
    return (c * dx + s * dy, -s * dx + c * dy)


def frame_to_world(start: Pose, pts: ArrayLike) -> np.ndarray:
    """Points ``(..., 2)`` of a robot's own frame in the world frame (the inverse of :func:`to_frame`)."""
    c, s = math.cos(start[2]), math.sin(start[2])
    p = np.asarray(pts, dtype=float)
    return np.stack([start[0] + c * p[..., 0] - s * p[..., 1], start[1] + s * p[..., 0] + c * p[..., 1]], axis=-1)
