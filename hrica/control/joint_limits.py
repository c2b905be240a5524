r"""Joint-limit weighting of the pseudo-inverse (paper §III-A, eqs 8–9)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import InvalidParameterError

__all__ = ["joint_limit_gradient", "joint_limit_weights"]


def _check_limits(lower: NDArray[np.float64], upper: NDArray[np.float64]) -> None:
    if lower.shape != upper.shape:
        raise InvalidParameterError(
            f"lower and upper limits differ in shape: {lower.shape} vs {upper.shape}"
        )
    bad = np.flatnonzero(~(lower < upper))
    if bad.size:
        raise InvalidParameterError(
            f"joint limits need lower < upper; violated at joints {bad.tolist()}: "
            f"lower={lower[bad].tolist()}, upper={upper[bad].tolist()}"
        )


def joint_limit_gradient(q: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> NDArray[np.float64]:
    r"""∂H/∂θ_i of the joint-limit performance criterion, eq 9, shape (n,).

    .. math::
        \frac{\partial H}{\partial \theta_i} =
        \frac{(\theta_{i,max} - \theta_{i,min})^2 (2\theta_i - \theta_{i,max} - \theta_{i,min})}
             {4 (\theta_i - \theta_{i,max})^2 (\theta_i - \theta_{i,min})^2}

    It is zero at the middle of the range θ* = (θ_max + θ_min)/2 and tends to ±∞ at the limits;
    exactly at a limit it is ``±inf`` (sign of 2θ − θ_max − θ_min).

    Args:
        q: Joint angles θ, shape (n,) [rad].
        lower: θ_min, shape (n,) [rad].
        upper: θ_max, shape (n,) [rad].

    Raises:
        InvalidParameterError: limits with lower ≥ upper or of mismatched shape.
    """
    q = np.asarray(q, dtype=float)
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    _check_limits(lo, hi)
    with np.errstate(divide="ignore", invalid="ignore"):  # ±inf at a limit: num / (+0)
        return _eq9(q, lo, hi)


def _eq9(q, lo, hi):
    """∂H/∂θ of eq 9 as written, no checks: the one place the formula stands."""
    dq_hi = q - hi
    dq_lo = q - lo
    return (hi - lo) ** 2 * (2.0 * q - hi - lo) / (4.0 * dq_hi * dq_hi * dq_lo * dq_lo)


def joint_limit_weights(q: ArrayLike, lower: ArrayLike, upper: ArrayLike) -> NDArray[np.float64]:
    r"""Diagonal of the weighting matrix W, eq 8: W_ii = 1 + |∂H/∂θ_i|, shape (n,).

    W_ii = 1 at the middle of the range and → ∞ at a limit, so W⁻¹_ii → 0 and the joint stops
    taking part in the task. At or beyond a limit W_ii = ``inf`` (W⁻¹_ii = 0): the formula of
    eq 9 falls again outside the range, which would free a joint that is already past its limit.
    """
    q = np.asarray(q, dtype=float)
    lo = np.asarray(lower, dtype=float)
    hi = np.asarray(upper, dtype=float)
    inside = (q > lo) & (q < hi)
    if inside.all():  # the hot path of the control loop: no division by zero possible
        if lo.shape != hi.shape:
            _check_limits(lo, hi)
        return 1.0 + np.abs(_eq9(q, lo, hi))
    w = 1.0 + np.abs(joint_limit_gradient(q, lo, hi))
    return np.where(inside, w, np.inf)
