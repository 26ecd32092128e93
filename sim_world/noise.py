"""Counter-based random draws: a value depends only on its key (seed, stream, indices).

The world never consumes a sequential generator for per-sample noise, so the sensor stream is
bit-identical however processes are scheduled or in which order robots are handled.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

U64 = np.uint64
_M1 = U64(0xBF58476D1CE4E5B9)
_M2 = U64(0x94D049BB133111EB)
_GOLD = U64(0x9E3779B97F4A7C15)


def _mix(z: NDArray[np.uint64]) -> NDArray[np.uint64]:
    """splitmix64 finalizer (Steele, Lea & Flood 2014)."""
    with np.errstate(over="ignore"):
        z = (z ^ (z >> U64(30))) * _M1
        z = (z ^ (z >> U64(27))) * _M2
        return z ^ (z >> U64(31))


def hash_keys(*keys: NDArray[np.int64] | int) -> NDArray[np.uint64]:
    """Hash integer key arrays (broadcast together) into uniform 64-bit words."""
    arrays = np.broadcast_arrays(*[np.asarray(k, dtype=np.int64) for k in keys])
    h = np.zeros(arrays[0].shape, dtype=U64)
    with np.errstate(over="ignore"):
        for a in arrays:
            h = _mix(h ^ (a.astype(U64) + _GOLD))
    return h


def uniform(*keys: NDArray[np.int64] | int) -> NDArray[np.float64]:
    """U(0, 1) draws keyed by integers; never exactly 0."""
    h = hash_keys(*keys)
    return ((h >> U64(11)).astype(np.float64) + 0.5) / float(1 << 53)


def normal(*keys: NDArray[np.int64] | int) -> NDArray[np.float64]:
    """Standard normal draws keyed by integers (Box-Muller on two hashed uniforms)."""
    u1 = uniform(*keys, 1)
    u2 = uniform(*keys, 2)
    return np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2)


# streams: one integer per kind of draw
SHADOWING, MULTIPATH, COMPASS, DRIFT_DIST, DRIFT_TURN = 11, 12, 13, 14, 15
