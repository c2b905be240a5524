r"""The end-effector repulsion magnitude (paper §IV-B, eq 19, after Flacco et al. [8]) and the
resultant of eqs 20–21.

:func:`repulsion_magnitude` is the definition of eq 19 (numpy); :func:`magnitude_of` is the
same formula on one float, for the compiled control cycle (:mod:`hrica.fast`), tested equal to
it. :func:`resultant` sums the per-obstacle terms (eqs 20–21) and runs both interpreted and
compiled.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import positive
from ..exceptions import InvalidParameterError

__all__ = ["logistic", "magnitude_of", "repulsion_magnitude", "resultant"]

_LOG2 = math.log(2.0)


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
    v = v_max * logistic((np.maximum(e, 0.0) * (2.0 / rho) - 1.0) * b)
    return float(v) if v.ndim == 0 else v


def logistic(x: ArrayLike) -> NDArray[np.float64]:
    """σ(x) = 1 / (1 + e^x), element-wise, without overflow for large x: the sigmoid of eq 19
    (x = (2η/ρ − 1) b) and of the velocity-aware escape weight (x = (1 − 2a/V̇_r,max) c)."""
    return np.exp(-np.logaddexp(0.0, x))


def magnitude_of(eta: float, v_max: float, rho: float, b: float) -> float:
    """v_mag(η) of eq 19 for one float: the compiled cycle's form (:mod:`hrica.fast`), tested
    equal to :func:`repulsion_magnitude`, the definition (numpy's ``logaddexp(0, x)`` written
    out: log(1 + e^x) without overflow)."""
    x = (max(eta, 0.0) * (2.0 / rho) - 1.0) * b
    if x == 0.0:
        lse = _LOG2
    elif x < 0.0:
        lse = math.log1p(math.exp(x))
    else:
        lse = x + math.log1p(math.exp(-x))
    return v_max * math.exp(-lse)


def resultant(within, distances, directions, magnitudes, f) -> int:
    r"""Eqs 20–21 from the per-obstacle terms, n_o obstacles:

        f_i = Σ_{k in range} v_mag(η_k) d_k,     f_r = v_mag(η_min) f_i / ‖f_i‖

    (f_r = 0 when nothing is in range or ‖f_i‖ < 10⁻¹²), written into ``f`` = [f_i; f_r],
    shape (6,) [m/s]. ``within`` (n_o,), ``distances`` η_k (n_o,) [m], ``directions`` d_k
    (n_o, 3), ``magnitudes`` v_mag(η_k) (n_o,) [m/s]. Returns the index of the closest obstacle
    in range (the first of ties), −1 if none. Plain loops on floats: the same function runs
    interpreted and compiled by Numba.
    """
    f0 = 0.0
    f1 = 0.0
    f2 = 0.0
    closest = -1
    m_closest = 0.0
    d_closest = math.inf
    for k in range(within.shape[0]):
        if within[k]:
            m = magnitudes[k]
            f0 = f0 + m * directions[k, 0]
            f1 = f1 + m * directions[k, 1]
            f2 = f2 + m * directions[k, 2]
            if distances[k] < d_closest:
                closest = k
                m_closest = m
                d_closest = distances[k]
    f[0], f[1], f[2] = f0, f1, f2
    norm = math.sqrt(f0 * f0 + f1 * f1 + f2 * f2)
    if closest < 0 or norm < 1e-12:
        f[3], f[4], f[5] = 0.0, 0.0, 0.0
    else:
        g = m_closest / norm
        f[3], f[4], f[5] = g * f0, g * f1, g * f2
    return closest
