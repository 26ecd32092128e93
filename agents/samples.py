"""A bounded set of RSSI samples that merges instead of forgetting.

At capacity, the closest pair of samples (after adding the new one) is replaced by their
weighted average: position and RSSI averaged with weights ``w``, weights summed. A merged sample of
weight ``w`` then has noise variance ``s_n^2 / w`` (the pair's independent noise averages; what they
share, the field ``f`` at nearly one place, stays in the GP). Unlike eviction this keeps the
information of every sample, which is what a long run needs; the cost stays O(M^2) per sample.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from agents.kernels import sqdist
from swarm.errors import EstimationError

Array = NDArray[np.float64]


class SampleSet:
    def __init__(self, capacity: int) -> None:
        if capacity < 2:
            raise EstimationError(f"sample capacity: expected >= 2, got {capacity}")
        self.capacity = capacity
        self.X = np.zeros((0, 2))
        self.y = np.zeros(0)
        self.w = np.zeros(0)
        self.merged = 0

    @property
    def n(self) -> int:
        return len(self.y)

    def add(self, x: Array | tuple[float, float], y: float) -> None:
        x = np.asarray(x, dtype=float).reshape(2)
        if not (np.isfinite(x).all() and np.isfinite(y)):
            raise EstimationError(f"sample: expected finite position and RSSI, got x={x}, y={y}")
        self.X = np.vstack([self.X, x])
        self.y = np.append(self.y, float(y))
        self.w = np.append(self.w, 1.0)
        if self.n > self.capacity:
            self._merge_closest()

    def _merge_closest(self) -> None:
        d2 = sqdist(self.X, self.X)
        d2[np.diag_indices(self.n)] = np.inf
        i, j = sorted(np.unravel_index(int(np.argmin(d2)), d2.shape))
        wi, wj = self.w[i], self.w[j]
        self.X[i] = (wi * self.X[i] + wj * self.X[j]) / (wi + wj)
        self.y[i] = (wi * self.y[i] + wj * self.y[j]) / (wi + wj)
        self.w[i] = wi + wj
        self.X = np.delete(self.X, j, axis=0)
        self.y = np.delete(self.y, j)
        self.w = np.delete(self.w, j)
        self.merged += 1
