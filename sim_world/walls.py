"""Walls: straight segments that attenuate the signal crossing them and that robots cannot pass.

Crossing (the radio): the AP-robot segment crosses a wall when it meets the wall segment and is
not collinear with it. A wall is half-open: it includes its ``from`` end, not its ``to`` end, so a
wall drawn as two pieces (or two walls meeting at a corner, ``to`` of one being ``from`` of the
next) is crossed once where they meet. A signal grazing along a wall (collinear) does not cross
it. Everything is vectorized over robots and walls, pure numpy.

Motion: a robot's centre keeps at least its radius from every wall, and no step may cross one.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


def _orient(o: Array, a: Array, p: Array) -> Array:
    """Sign of the cross product (a - o) x (p - o), broadcast."""
    return np.sign((a[..., 0] - o[..., 0]) * (p[..., 1] - o[..., 1])
                   - (a[..., 1] - o[..., 1]) * (p[..., 0] - o[..., 0]))


@dataclass(frozen=True)
class Walls:
    start: Array  # (W, 2) each wall's ``from``
    end: Array  # (W, 2) each wall's ``to``
    loss_db: Array  # (W,)

    @staticmethod
    def make(walls: Sequence[tuple[tuple[float, float], tuple[float, float], float]]) -> Walls:
        if not walls:
            return NO_WALLS
        a = np.array([w[0] for w in walls], float)
        b = np.array([w[1] for w in walls], float)
        return Walls(a, b, np.array([w[2] for w in walls], float))

    def __len__(self) -> int:
        return len(self.loss_db)

    def crossed(self, P: Array, src: Array | tuple[float, float]) -> NDArray[np.bool_]:
        """(n, W): whether the segment from ``src`` to each point of ``P`` (n, 2) crosses each wall."""
        P = np.asarray(P, float).reshape(-1, 2)
        if not len(self):
            return np.zeros((len(P), 0), bool)
        s = np.broadcast_to(np.asarray(src, float), P.shape)[:, None, :]  # (n, 1, 2)
        p = P[:, None, :]
        a, b = self.start[None], self.end[None]  # (1, W, 2)
        s_a, s_b = _orient(s, p, a), _orient(s, p, b)  # wall ends against the signal's line
        t_s, t_p = _orient(a, b, s), _orient(a, b, p)  # signal ends against the wall's line
        straddle = (s_a * s_b < 0) | ((s_a == 0) & (s_b != 0))  # half-open: ``from`` in, ``to`` out
        return straddle & (t_s * t_p <= 0)

    def loss(self, P: Array, src: Array | tuple[float, float]) -> Array:
        """(n,): the dB every crossed wall takes off the signal from ``src`` to each point."""
        if not len(self):
            return np.zeros(len(np.asarray(P).reshape(-1, 2)))
        return self.crossed(P, src).astype(float) @ self.loss_db

    def distance(self, p: Array) -> Array:
        """(W,): distance of point ``p`` (2,) to each wall segment."""
        d = self.end - self.start
        t = np.clip(((p - self.start) * d).sum(1) / np.maximum((d * d).sum(1), 1e-300), 0.0, 1.0)
        return np.hypot(*(p - (self.start + t[:, None] * d)).T)

    def blocks(self, p0: Array, p1: Array, clearance: float) -> bool:
        """Whether a step from ``p0`` to ``p1`` touches any wall or ends closer than ``clearance``."""
        if not len(self):
            return False
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        a, b = self.start, self.end
        touch = ((_orient(p0, p1, a) * _orient(p0, p1, b) <= 0)
                 & (_orient(a, b, p0) * _orient(a, b, p1) <= 0))
        return bool(touch.any() or (self.distance(p1) < clearance).any())


NO_WALLS = Walls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
