r"""Keep a joint velocity command within the robot's limits."""

from __future__ import annotations

import math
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


def _limit_scalar(
    u: list[float],
    q: list[float],
    lower_m: list[float],
    upper_m: list[float],
    velocity_limit: list[float],
    dt: float,
) -> tuple[list[float], float, list[bool]]:
    """:func:`limit_command` in scalar arithmetic; ``lower_m = θ_min + m``, ``upper_m = θ_max − m``.

    Returns ``(u, scale, clipped)`` as lists (cheaper than numpy for the n ≤ 15 of one robot).
    The limits must be finite and ``velocity_limit`` > 0 (the caller checks once).
    """
    excess = 0.0
    for ui, vi in zip(u, velocity_limit, strict=True):
        a = abs(ui)
        if not a < math.inf:  # inf or NaN: a non-finite command becomes a stop
            u = [0.0] * len(u)
            excess = 0.0
            break
        if a / vi > excess:
            excess = a / vi
    scale = 1.0 / excess if excess > 1.0 else 1.0
    out: list[float] = []
    clipped: list[bool] = []
    for ui, vi, qi, lo, hi in zip(u, velocity_limit, q, lower_m, upper_m, strict=True):
        if scale < 1.0:  # (the clip only removes the rounding of u·s past ±u_max)
            ui = min(max(ui * scale, -vi), vi)
        top = max(0.0, (hi - qi) / dt)
        bottom = min(0.0, (lo - qi) / dt)
        if ui > top:
            out.append(top)
            clipped.append(True)
        elif ui < bottom:
            out.append(bottom)
            clipped.append(True)
        else:
            out.append(ui)
            clipped.append(False)
    return out, scale, clipped
