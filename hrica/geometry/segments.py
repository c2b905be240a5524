r"""Closest points between line segments, vectorised: the ground truth of capsule distances."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["SegmentDistances", "capsule_distances", "segment_distances"]


class SegmentDistances(NamedTuple):
    """Closest points of segment pairs.

    Attributes:
        distance: ‖c1 − c2‖, shape (...,) [m].
        c1: Closest point on the first segment, shape (..., 3) [m].
        c2: Closest point on the second segment, shape (..., 3) [m].
    """

    distance: NDArray[np.float64]
    c1: NDArray[np.float64]
    c2: NDArray[np.float64]


def segment_distances(
    a1: ArrayLike, b1: ArrayLike, a2: ArrayLike, b2: ArrayLike, eps: float = 1e-12
) -> SegmentDistances:
    r"""Distance between segments [a1, b1] and [a2, b2], broadcast over leading axes.

    Minimises ‖(a1 + s d1) − (a2 + t d2)‖ over s, t ∈ [0, 1] (the clamped two-step solution
    of Ericson, *Real-Time Collision Detection*, 2005, §5.1.9), degenerate segments (points)
    included.
    """
    a1, b1, a2, b2 = (np.asarray(x, dtype=float) for x in (a1, b1, a2, b2))
    d1, d2, r = b1 - a1, b2 - a2, a1 - a2
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > eps, np.clip((b * f - c * e) / denom, 0.0, 1.0), 0.0)
        s = np.where(a <= eps, 0.0, s)
        t = np.where(e > eps, (b * s + f) / e, 0.0)
        # t outside [0, 1]: clamp it and recompute s for the clamped t
        t_c = np.clip(t, 0.0, 1.0)
        s_c = np.where(a > eps, np.clip((t_c * b - c) / a, 0.0, 1.0), 0.0)
    s = np.where(t != t_c, s_c, s)
    t = t_c
    c1 = a1 + s[..., None] * d1
    c2 = a2 + t[..., None] * d2
    return SegmentDistances(np.linalg.norm(c1 - c2, axis=-1), c1, c2)


def capsule_distances(
    a1: ArrayLike, b1: ArrayLike, r1: ArrayLike, a2: ArrayLike, b2: ArrayLike, r2: ArrayLike
) -> NDArray[np.float64]:
    """Signed-free capsule distances: segment distance − r1 − r2 (≤ 0 when they overlap) [m]."""
    return segment_distances(a1, b1, a2, b2).distance - np.asarray(r1) - np.asarray(r2)
