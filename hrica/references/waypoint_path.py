r"""A time-parametrised path through waypoints: the rectangle task of Experiment 2."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._validation import positive
from ..control.quaternion import quaternion_from_rotation
from ..exceptions import InvalidReferenceError
from .sample import ReferenceSample

__all__ = ["WaypointPath", "rectangle_waypoints"]


def rectangle_waypoints(
    centre: ArrayLike, width: float = 0.3, height: float = 0.2, plane: str = "yz"
) -> np.ndarray:
    """Four corners of a ``width`` × ``height`` [m] rectangle centred on ``centre``, shape (4, 3).

    ``plane`` names the two base-frame axes the rectangle spans ("yz": a vertical plane facing
    the robot's front; "xy": horizontal).
    """
    c = np.asarray(centre, dtype=float)
    axes = {"x": 0, "y": 1, "z": 2}
    if len(plane) != 2 or any(a not in axes for a in plane) or plane[0] == plane[1]:
        raise InvalidReferenceError(f"plane must be two of x, y, z (e.g. 'yz'), got {plane!r}")
    i, j = axes[plane[0]], axes[plane[1]]
    corners = []
    for si, sj in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
        p = c.copy()
        p[i] += si * width / 2
        p[j] += sj * height / 2
        corners.append(p)
    return np.array(corners)


class WaypointPath:
    r"""Visit waypoints in a loop with smooth, rest-to-rest segments.

    Segment k goes from w_k to w_{k+1} (cyclically) in ``segment_time`` T with the quintic
    time scaling s(τ) = 10τ³ − 15τ⁴ + 6τ⁵, τ = t/T, so p_d is C² and ṗ_d is zero at every
    waypoint: there are no velocity jumps at the corners. The orientation is constant.

    Args:
        waypoints: Corners, shape (M, 3) [m], M ≥ 2.
        segment_time: T, duration of one segment [s].
        rotation: Constant R_d (default I).
        loop: Return from the last waypoint to the first (a closed path) and repeat.
        start: Optional position to move from to the first waypoint in the first segment.
    """

    def __init__(
        self,
        waypoints: ArrayLike,
        segment_time: float = 3.0,
        rotation: ArrayLike | None = None,
        *,
        loop: bool = True,
        start: ArrayLike | None = None,
    ) -> None:
        w = np.asarray(waypoints, dtype=float)
        if w.ndim != 2 or w.shape[1] != 3 or len(w) < 2 or not np.all(np.isfinite(w)):
            raise InvalidReferenceError(
                f"waypoints must be a finite (M, 3) array with M ≥ 2, got shape {w.shape}"
            )
        self.waypoints = w
        self.segment_time = positive(segment_time, "segment_time")
        R = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
        self.q_d = quaternion_from_rotation(R)
        pts = list(w) + ([w[0]] if loop else [])
        if start is not None:
            pts = [np.asarray(start, dtype=float), *pts]
        self._points = np.array(pts)
        self.loop = loop
        self._lead = 1 if start is not None else 0

    @property
    def duration(self) -> float:
        """Time of one pass (including the optional approach segment) [s]."""
        return (len(self._points) - 1) * self.segment_time

    def sample(self, t: float) -> ReferenceSample:
        """p_d(t), ṗ_d(t) and the constant orientation at time ``t`` [s]."""
        T = self.segment_time
        n_seg = len(self._points) - 1
        k = int(np.floor(t / T)) if t > 0 else 0
        if k >= n_seg:
            if self.loop:  # after the first pass, cycle through the closed loop only
                cyc = n_seg - self._lead
                k = self._lead + (k - self._lead) % cyc
                tau = (t / T) - np.floor(t / T)
            else:
                k, tau = n_seg - 1, 1.0
        else:
            tau = max(t, 0.0) / T - k
        a, b = self._points[k], self._points[k + 1]
        s = tau**3 * (10 - 15 * tau + 6 * tau**2)
        ds = 30 * tau**2 * (1 - tau) ** 2 / T
        return ReferenceSample(a + s * (b - a), ds * (b - a), self.q_d, np.zeros(3))
