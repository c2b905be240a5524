"""Frame-to-frame velocity of obstacle clusters by nearest-centroid association.

Each cluster of the new frame is matched to the nearest unmatched centroid of the previous
frame (greedy, closest pairs first) if it is within ``max_jump`` [m]; its velocity is then
v = (c_k − c_{k−1}) / (t_k − t_{k−1}), optionally smoothed exponentially,
v ← α v_new + (1 − α) v_old. Unmatched clusters get zero velocity (unknown).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._validation import positive
from ..exceptions import InvalidParameterError

__all__ = ["CentroidTracker"]


class CentroidTracker:
    """Associate cluster centroids across frames and estimate their velocities.

    Args:
        max_jump: Largest centroid displacement between two frames for a match [m].
        smoothing: α ∈ (0, 1], weight of the new velocity (1 = no smoothing).
    """

    def __init__(self, max_jump: float = 0.3, smoothing: float = 1.0) -> None:
        self.max_jump = positive(max_jump, "max_jump")
        if not 0 < smoothing <= 1:
            raise InvalidParameterError(f"smoothing must be in (0, 1], got {smoothing!r}")
        self.smoothing = float(smoothing)
        self._c = np.zeros((0, 3))
        self._v = np.zeros((0, 3))
        self._ids = np.zeros(0, dtype=np.int64)
        self._t: float | None = None
        self._next_id = 0

    def reset(self) -> None:
        """Forget the previous frame."""
        self.__init__(self.max_jump, self.smoothing)  # type: ignore[misc]

    def update(
        self, centroids: NDArray[np.float64], stamp: float
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Velocities (K, 3) [m/s] and track ids (K,) for the centroids (K, 3) of a frame."""
        c = np.asarray(centroids, dtype=np.float64).reshape(-1, 3)
        v = np.zeros_like(c)
        ids = np.full(len(c), -1, dtype=np.int64)
        dt = None if self._t is None else stamp - self._t
        if dt is not None and dt > 0 and len(c) and len(self._c):
            d = np.linalg.norm(c[:, None, :] - self._c[None, :, :], axis=2)
            used_prev: set[int] = set()
            for flat in np.argsort(d, axis=None):
                i, j = divmod(int(flat), d.shape[1])
                if d[i, j] > self.max_jump:
                    break
                if ids[i] >= 0 or j in used_prev:
                    continue
                used_prev.add(j)
                ids[i] = self._ids[j]
                v_new = (c[i] - self._c[j]) / dt
                v[i] = self.smoothing * v_new + (1 - self.smoothing) * self._v[j]
        for i in np.flatnonzero(ids < 0):
            ids[i] = self._next_id
            self._next_id += 1
        self._c, self._v, self._ids, self._t = c.copy(), v.copy(), ids.copy(), float(stamp)
        return v, ids
