r"""The end-effector repulsion magnitude (paper §IV-B, eq 19, after Flacco et al. [8])."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import positive
from ..exceptions import InvalidParameterError

__all__ = ["repulsion_magnitude"]


def repulsion_magnitude(
    eta: ArrayLike, v_max: float = 0.35, rho: float = 0.6, b: float = 9.0
) -> NDArray[np.float64] | float:
    r"""Magnitude of the end-effector repulsive velocity, eq 19.

        v_mag(η) = v_max / (1 + e^{(η · 2/ρ − 1) b})

    It falls from v_max/(1 + e^{−b}) at η = 0 through v_max/2 at η = ρ/2 to v_max/(1 + e^{b})
    at η = ρ (the limits stated under eq 19). Negative distances (contact) are evaluated at
    η = 0, the largest magnitude.

    Args:
        eta: Distance η_{E,O} [m] between end effector and obstacle, scalar or array.
        v_max: Maximum magnitude v_max > 0 [m/s] (the paper: 0.35).
        rho: Range of influence ρ > 0 [m] (the paper: 0.6).
        b: Slope b > 0 (the paper: 9).

    Returns:
        v_mag [m/s], same shape as ``eta`` (a float for a scalar).
    """
    e = np.asarray(eta, dtype=np.float64)
    if not np.all(np.isfinite(e)):
        raise InvalidParameterError(f"eta (η) must be finite, got {eta!r}")
    v_max, rho, b = positive(v_max, "v_max"), positive(rho, "rho"), positive(b, "b")
    x = (np.maximum(e, 0.0) * (2.0 / rho) - 1.0) * b
    # v_max / (1 + e^x) written without overflow for large x
    v = v_max * np.exp(-np.logaddexp(0.0, x))
    return float(v) if v.ndim == 0 else v
