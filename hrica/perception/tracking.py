"""Frame-to-frame velocity of obstacle clusters by nearest-centroid association.

Each cluster of the new frame is matched to the nearest unmatched centroid of the previous
frame (greedy, closest pairs first) if it is within ``max_jump`` [m]; its velocity is then
v = (c_k − c_{k−1}) / (t_k − t_{k−1}), optionally smoothed exponentially,
v ← α v_new + (1 − α) v_old. Unmatched clusters get zero velocity (unknown).

Near part (``near`` given to :meth:`CentroidTracker.update`): a person's centroid hardly moves
when only a hand reaches for the arm, but the hand is what comes close. Given per cluster the
centroid m_k of its *near part* (the pipeline's: its points within a radius of its front, the
part closest to the robot) and the unit direction n̂_k from there toward the robot, a matched
cluster whose near part moved by at most ``near_max_speed``·Δt in each of its last frames
(j ≤ ``near_frames`` of them) gets the approach speed
a = max(n̂_kᵀ(m_k − m_{k−j})/(t_k − t_{k−j}), n̂_kᵀv_c) along n̂_k and the centroid's
velocity v_c across it: v = v_c + (a − n̂_kᵀv_c) n̂_k (then smoothed alike). The baseline of
several frames divides the near centroid's jitter (points of its ball crossing η_lim as the
arm moves, depth noise) by j at the cost of a lag of j/2 frames. The near part only ever adds
approach toward the robot (a conservative estimate: never less than the centroid's), and its
sideways jitter (the front sliding over a face as noise changes which point is closest) is
left out.
A larger step is a different part becoming the front (the head instead of the hand), not
motion: the centroid's velocity is used for that frame and the near part's history restarts.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .._validation import positive, positive_int
from ..exceptions import InvalidParameterError

__all__ = ["CentroidTracker"]


class CentroidTracker:
    """Associate cluster centroids across frames and estimate their velocities.

    Args:
        max_jump: Largest centroid displacement between two frames for a match [m].
        smoothing: α ∈ (0, 1], weight of the new velocity (1 = no smoothing).
        near_max_speed: Fastest a near part is believed to move [m/s] (default 2.0, the hand
            speed of ISO 13855); a faster step of the near centroid falls back to the centroid.
        near_frames: Longest baseline of the near part's velocity, j ≤ ``near_frames`` frames
            (≥ 1; default 3, 0.1 s at 30 Hz).
    """

    def __init__(
        self,
        max_jump: float = 0.3,
        smoothing: float = 1.0,
        near_max_speed: float = 2.0,
        near_frames: int = 3,
    ) -> None:
        self.max_jump = positive(max_jump, "max_jump")
        if not 0 < smoothing <= 1:
            raise InvalidParameterError(f"smoothing must be in (0, 1], got {smoothing!r}")
        self.smoothing = float(smoothing)
        self.near_max_speed = positive(near_max_speed, "near_max_speed")
        self.near_frames = positive_int(near_frames, "near_frames")
        self._c = np.zeros((0, 3))
        self._h: list[list[tuple[float, NDArray[np.float64]]]] = []  # near parts (t, m)
        self._v = np.zeros((0, 3))
        self._ids = np.zeros(0, dtype=np.int64)
        self._t: float | None = None
        self._next_id = 0

    def reset(self) -> None:
        """Forget the previous frame."""
        self.__init__(self.max_jump, self.smoothing, self.near_max_speed, self.near_frames)  # type: ignore[misc]

    def update(
        self,
        centroids: NDArray[np.float64],
        stamp: float,
        near: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """Velocities (K, 3) [m/s] and track ids (K,) for the centroids (K, 3) of a frame;
        ``near``: the centroids m of the clusters' near parts (K, 3) [m] and the unit
        directions n̂ from them toward the robot (K, 3) (NaN rows: none), or None (the
        centroids' velocities)."""
        c = np.asarray(centroids, dtype=np.float64).reshape(-1, 3)
        m = n = None
        if near is not None:
            m, n = (np.asarray(a, dtype=np.float64).reshape(-1, 3) for a in near)
            if len(m) != len(c) or len(n) != len(c):
                raise InvalidParameterError(
                    f"near: {len(m)} centroids and {len(n)} directions for {len(c)} clusters"
                )
        v = np.zeros_like(c)
        ids = np.full(len(c), -1, dtype=np.int64)
        hist: list[list[tuple[float, NDArray[np.float64]]]] = [[] for _ in range(len(c))]
        ok = np.zeros(len(c), dtype=bool)  # a near part with a direction
        if m is not None and n is not None:
            ok = np.isfinite(m).all(axis=1) & np.isfinite(n).all(axis=1)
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
                h = self._h[j] if ok[i] else []
                if h and np.linalg.norm(m[i] - h[-1][1]) <= self.near_max_speed * dt:  # type: ignore[index]
                    hist[i] = h[max(0, len(h) - self.near_frames) :]
                    t0, m0 = hist[i][0]
                    a_c = float(n[i] @ v_new)  # type: ignore[index]
                    a = float(n[i] @ (m[i] - m0)) / (stamp - t0)  # type: ignore[index]
                    v_new = v_new + max(a - a_c, 0.0) * n[i]  # type: ignore[index]
                v[i] = self.smoothing * v_new + (1 - self.smoothing) * self._v[j]
        for i in np.flatnonzero(ids < 0):
            ids[i] = self._next_id
            self._next_id += 1
        self._c, self._v, self._ids, self._t = c.copy(), v.copy(), ids.copy(), float(stamp)
        for i in np.flatnonzero(ok):
            hist[i] = [*hist[i], (float(stamp), m[i].copy())]  # type: ignore[index]
        self._h = hist
        return v, ids
