r"""Keep a joint velocity command within the robot's limits."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["LimitedCommand", "limit_command"]


class LimitedCommand(NamedTuple):
    """A command after :func:`limit_command`.

    Attributes:
        u: The command, shape (n,) [rad/s].
        scale: Uniform factor ≤ 1 applied for the velocity limits (1 if none bit).
        clipped: Joints whose outward motion was cut at a position bound, shape (n,) bool.
    """

    u: NDArray[np.float64]
    scale: float
    clipped: NDArray[np.bool_]


def limit_command(
    u: NDArray[np.float64],
    q: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    velocity_limit: NDArray[np.float64],
    dt: float,
    margin: float,
) -> LimitedCommand:
    r"""Scale ``u`` into the velocity limits, then stop outward motion at the position bounds.

    1. Velocity limits keep the direction: u ← s u with s = min(1, min_i u_max,i / |u_i|).
    2. Position bounds [θ_min + m, θ_max − m] (m = ``margin``): a joint may not leave them within
       one period ``dt``, u_i ≤ max(0, (θ_max − m − θ_i)/dt) and u_i ≥ min(0, (θ_min + m − θ_i)/dt).
       A joint already outside the bounds is never pushed further out, and may move back in.

    A non-finite ``u`` (it cannot happen with finite inputs, but the output is a safety boundary)
    becomes zero.
    """
    if not np.isfinite(u).all():
        u = np.zeros_like(u)
    excess = float(np.max(np.abs(u) / velocity_limit)) if u.size else 0.0
    scale = 1.0 / excess if excess > 1.0 else 1.0
    if scale < 1.0:
        u = np.clip(u * scale, -velocity_limit, velocity_limit)  # clip: rounding of u·s only
    hi = np.maximum(0.0, (upper - margin - q) / dt)
    lo = np.minimum(0.0, (lower + margin - q) / dt)
    clipped = (u > hi) | (u < lo)
    if clipped.any():
        u = np.clip(u, lo, hi)
    return LimitedCommand(u, scale, clipped)
