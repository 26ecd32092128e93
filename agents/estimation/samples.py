"""A bounded set of RSSI samples that merges instead of forgetting.

At capacity, the closest pair of samples (after adding the new one) is replaced by their
weighted average: position and RSSI averaged with weights ``w``, weights summed. A merged sample of
weight ``w`` then has noise variance ``s_n^2 / w`` (the pair's independent noise averages; what they
share, the field ``f`` at nearly one place, stays in the GP). Unlike eviction this keeps the
information of every sample, which is what a long run needs; the cost is O(M) per sample.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from swarm.errors import EstimationError

Array = NDArray[np.float64]


def _d2(X: Array, x: Array) -> Array:
    """Squared distances of the rows of ``X`` to ``x`` (exact differences: symmetric). Three
    array operations: an agent adds a sample every tick, where numpy's per-call cost is the work."""
    d = X - x
    np.square(d, out=d)
    return d.sum(1)  # two terms: dx^2 + dy^2, rounded once, as written out


class SampleSet:
    """Samples with each one's nearest neighbour kept up to date, so finding the closest pair is
    O(M) per added sample rather than a full O(M^2) distance matrix. The arrays are preallocated
    to capacity (one sample over it while merging) and updated in place: an agent adds a sample
    every tick, and appending reallocates every array each time. ``X``, ``y``, ``w`` are views of
    the first ``n`` rows: valid until the next :meth:`add` (copy what is kept)."""

    def __init__(self, capacity: int) -> None:
        if capacity < 2:
            raise EstimationError(f"sample capacity: expected >= 2, got {capacity}")
        self.capacity = capacity
        size = capacity + 1
        self._X = np.zeros((size, 2))
        self._y = np.zeros(size)
        self._w = np.zeros(size)
        self._nn_d2 = np.zeros(size)  # squared distance of each sample to its nearest other sample
        self._nn = np.zeros(size, dtype=int)  # and that sample's index
        self._n = 0
        self.merged = 0

    @property
    def n(self) -> int:
        return self._n

    @property
    def X(self) -> Array:  # noqa: N802  # the GP design matrix, as everywhere in agents.estimation
        return self._X[: self._n]

    @property
    def y(self) -> Array:
        return self._y[: self._n]

    @property
    def w(self) -> Array:
        return self._w[: self._n]

    @property
    def nn_d2(self) -> Array:
        return self._nn_d2[: self._n]

    @property
    def nn(self) -> NDArray[np.intp]:
        return self._nn[: self._n]

    def add(self, x: Array | tuple[float, float], y: float) -> None:
        x = np.asarray(x, dtype=float).reshape(2)
        x0, x1, y = float(x[0]), float(x[1]), float(y)
        if not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(y)):
            raise EstimationError(f"sample: expected finite position and RSSI, got x={x}, y={y}")
        n = self._n
        if n:
            d = _d2(self._X[:n], x)
            nn_d2, nn = self._nn_d2[:n], self._nn[:n]
            closer = d < nn_d2
            np.copyto(nn_d2, d, where=closer)
            np.copyto(nn, n, where=closer)
            k = int(d.argmin())
            self._nn_d2[n], self._nn[n] = d[k], k
        else:
            self._nn_d2[n], self._nn[n] = np.inf, 0
        self._X[n], self._y[n], self._w[n] = x, float(y), 1.0
        self._n = n + 1
        if self._n > self.capacity:
            self._merge_closest()

    def _refresh(self, idx: NDArray[np.intp]) -> None:
        """Recompute the nearest neighbour of the samples ``idx`` (one distance block for all)."""
        if not len(idx):
            return
        X = self.X
        d = X[idx, None, :] - X[None, :, :]
        D = d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]
        D[np.arange(len(idx)), idx] = np.inf
        k = np.argmin(D, axis=1)
        self._nn_d2[idx], self._nn[idx] = D[np.arange(len(idx)), k], k

    def _merge_closest(self) -> None:
        n = self._n
        X, y, w, nn_d2, nn = self._X, self._y, self._w, self._nn_d2, self._nn
        r = int(np.argmin(nn_d2[:n]))
        i, j = sorted((r, int(nn[r])))
        wi, wj = w[i], w[j]
        X[i] = (wi * X[i] + wj * X[j]) / (wi + wj)
        y[i] = (wi * y[i] + wj * y[j]) / (wi + wj)
        w[i] = wi + wj
        stale = (nn[:n] == i) | (nn[:n] == j)
        # sample j leaves: the rows after it move up one, in place
        for a in (X, y, w, nn_d2, nn):
            a[j : n - 1] = a[j + 1 : n]
        stale[j : n - 1] = stale[j + 1 : n]
        n = self._n = n - 1
        stale = stale[:n]
        nn_v, nn_d2_v = nn[:n], nn_d2[:n]
        nn_v[nn_v > j] -= 1
        # the merged sample moved: it may now be nearer to others than their neighbour was
        d = _d2(X[:n], X[i])
        d[i] = np.inf
        closer = d < nn_d2_v
        nn_d2_v[closer] = d[closer]
        nn_v[closer] = i
        stale[i] = True
        self._refresh(np.flatnonzero(stale & ~closer | (np.arange(n) == i)))
        self.merged += 1
