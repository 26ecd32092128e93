"""Radio channel of one AP (paper Eq. 12):

    rssi = rssi_d0 - 10 eta log10(max(d, d_min)) - walls(x) - shadowing(x) - multipath

``walls(x)`` is the sum of ``loss_db`` of every wall the AP-robot segment crosses
(:mod:`sim_world.walls`).

Shadowing is a spatial field fixed per (seed, AP): with ``shadowing_correlation = 0`` every 1 cm
cell gets an independent draw (the paper's independent noise, yet a revisited place gives the same
value); with a positive decorrelation distance ``d_c`` the field is Gaussian with the exponential
(Gudmundson 1991) correlation ``exp(-|x - x'| / d_c)``, synthesized by random Fourier features: the
spectral density of that kernel in 2-D is a bivariate Student t with one degree of freedom.
Multipath is an independent draw per (tick, robot, AP).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim_world.noise import MULTIPATH, SHADOWING, normal
from sim_world.walls import NO_WALLS, Walls

Array = NDArray[np.float64]
D_MIN = 0.05  # m: near-field clip
CELL = 0.01  # m: resolution of the independent shadowing field
N_FEATURES = 1024


@dataclass(frozen=True)
class Channel:
    """Frozen parameters of one AP's channel, including its shadowing field's features."""

    index: int
    position: tuple[float, float]
    rssi_d0: float
    eta: float
    shadowing_std: float
    correlation: float
    multipath_std: float
    quantize: bool
    seed: int
    omega: Array  # (F, 2) random frequencies (correlated field only)
    phase: Array  # (F,)
    walls: Walls = NO_WALLS

    @staticmethod
    def make(index: int, position: tuple[float, float], rssi_d0: float, eta: float,
             shadowing_std: float, correlation: float, multipath_std: float, quantize: bool,
             seed: int, walls: Walls = NO_WALLS) -> Channel:
        rng = np.random.default_rng([seed, SHADOWING, index])
        if correlation > 0:
            g = rng.normal(size=(N_FEATURES, 2)) / correlation
            chi = rng.chisquare(1, size=N_FEATURES)
            omega = g / np.sqrt(chi)[:, None]
            phase = rng.uniform(0, 2 * np.pi, N_FEATURES)
        else:
            omega, phase = np.zeros((0, 2)), np.zeros(0)
        return Channel(index, position, rssi_d0, eta, shadowing_std, correlation, multipath_std,
                       quantize, seed, omega, phase, walls)

    def mean(self, P: Array) -> Array:
        """Deterministic path loss at ``P`` of shape (n, 2), the walls' losses included."""
        d = np.hypot(P[:, 0] - self.position[0], P[:, 1] - self.position[1])
        return self.rssi_d0 - 10.0 * self.eta * np.log10(np.maximum(d, D_MIN)) - self.walls.loss(P, self.position)

    def shadowing(self, P: Array) -> Array:
        """The fixed shadowing field at ``P`` (dB), shape (n,)."""
        if self.shadowing_std == 0:
            return np.zeros(len(P))
        if self.correlation > 0:
            feats = np.cos(P @ self.omega.T + self.phase)
            return self.shadowing_std * np.sqrt(2.0 / len(self.phase)) * feats.sum(1)
        cells = np.floor(P / CELL).astype(np.int64)
        return self.shadowing_std * normal(self.seed, SHADOWING, self.index, cells[:, 0], cells[:, 1])

    def sample(self, P: Array, tick: int, robots: NDArray[np.int64]) -> Array:
        """Measured RSSI of robots ``robots`` at positions ``P`` on ``tick``."""
        mp = self.multipath_std * normal(self.seed, MULTIPATH, self.index, tick, robots)
        rssi = self.mean(P) - self.shadowing(P) - mp
        return np.round(rssi) if self.quantize else rssi
