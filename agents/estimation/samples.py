"""A bounded set of RSSI samples that merges instead of forgetting.

At capacity, the closest pair of samples (after adding the new one) is replaced by their
weighted average: position and RSSI averaged with weights ``w``, weights summed. A merged sample of
weight ``w`` then has noise variance ``s_n^2 / w`` (the pair's independent noise averages; what they
share, the field ``f`` at nearly one place, stays in the GP). Unlike eviction this keeps the
information of every sample, which is what a long run needs; the cost is O(M) per sample.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from swarm.errors import EstimationError

Array = NDArray[np.float64]


def _d2(X: Array, x: Array) -> Array:
    """Squared distances of the rows of ``X`` to ``x`` (exact differences: symmetric)."""
    d = X - x
    return d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]


class SampleSet:
    """Samples with each one's nearest neighbour kept up to date, so finding the closest pair is
    O(M) per added sample rather than a full O(M^2) distance matrix."""

    def __init__(self, capacity: int) -> None:
        if capacity < 2:
            raise EstimationError(f"sample capacity: expected >= 2, got {capacity}")
        self.capacity = capacity
        self.X = np.zeros((0, 2))
        self.y = np.zeros(0)
        self.w = np.zeros(0)
        self.nn_d2 = np.zeros(0)  # squared distance of each sample to its nearest other sample
        self.nn = np.zeros(0, dtype=int)  # and that sample's index
        self.merged = 0

    @property
    def n(self) -> int:
        return len(self.y)

    def add(self, x: Array | tuple[float, float], y: float) -> None:
        x = np.asarray(x, dtype=float).reshape(2)
        if not (np.isfinite(x).all() and np.isfinite(y)):
            raise EstimationError(f"sample: expected finite position and RSSI, got x={x}, y={y}")
        self._insert(x)
        self.y = np.append(self.y, float(y))
        self.w = np.append(self.w, 1.0)
        if self.n > self.capacity:
            self._merge_closest()

    def _insert(self, x: Array) -> None:
        d = _d2(self.X, x)
        closer = d < self.nn_d2
        self.nn_d2 = np.where(closer, d, self.nn_d2)
        self.nn = np.where(closer, self.n, self.nn)
        k = int(np.argmin(d)) if len(d) else 0
        self.nn_d2 = np.append(self.nn_d2, d[k] if len(d) else np.inf)
        self.nn = np.append(self.nn, k)
        self.X = np.vstack([self.X, x])

    def _refresh(self, idx: NDArray[np.intp]) -> None:
        """Recompute the nearest neighbour of the samples ``idx`` (one distance block for all)."""
        if not len(idx):
            return
        d = self.X[idx, None, :] - self.X[None, :, :]
        D = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
        D[np.arange(len(idx)), idx] = np.inf
        k = np.argmin(D, axis=1)
        self.nn_d2[idx], self.nn[idx] = D[np.arange(len(idx)), k], k

    def _merge_closest(self) -> None:
        r = int(np.argmin(self.nn_d2))
        i, j = sorted((r, int(self.nn[r])))
        wi, wj = self.w[i], self.w[j]
        self.X[i] = (wi * self.X[i] + wj * self.X[j]) / (wi + wj)
        self.y[i] = (wi * self.y[i] + wj * self.y[j]) / (wi + wj)
        self.w[i] = wi + wj
        stale = (self.nn == i) | (self.nn == j)
        self.X = np.delete(self.X, j, axis=0)
        self.y = np.delete(self.y, j)
        self.w = np.delete(self.w, j)
        self.nn_d2 = np.delete(self.nn_d2, j)
        self.nn = np.delete(self.nn, j)
        stale = np.delete(stale, j)
        self.nn = np.where(self.nn > j, self.nn - 1, self.nn)
        # the merged sample moved: it may now be nearer to others than their neighbour was
        d = _d2(self.X, self.X[i])
        d[i] = np.inf
        closer = d < self.nn_d2
        self.nn_d2 = np.where(closer, d, self.nn_d2)
        self.nn = np.where(closer, i, self.nn)
        stale[i] = True
        self._refresh(np.flatnonzero(stale & ~closer | (np.arange(self.n) == i)))
        self.merged += 1
