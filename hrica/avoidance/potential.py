r"""The link repulsive potential U_{L,O} and its gradient (paper §IV-A, eqs 16–17, after [4]).

    U_{L,O}(θ) = k_{L,O}/2 · (1/η_{L,O}(θ) − 1/η_lim)²   for η_{L,O} ≤ η_lim, 0 otherwise,

    ∇U_{L,O}(θ) = −k_{L,O}/η²_{L,O} · (1/η_{L,O} − 1/η_lim) · ∇η_{L,O}(θ),

    σ = Σ_k ∇U_{L,O_k}(θ)   (eq 16),      f_{L,O} = −∇U_{L,O}   (eq 17).

Both functions take η as a scalar or an array and work element-wise. U → ∞ as η → 0, so
callers saturate η at a small η_min > 0 first (see :class:`LinkPotentialField`); here η must
be > 0.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import positive
from ..exceptions import InvalidParameterError

__all__ = ["potential", "potential_gradient_scale"]


def _eta(eta: ArrayLike) -> NDArray[np.float64]:
    e = np.asarray(eta, dtype=np.float64)
    if not np.all(np.isfinite(e)) or np.any(e <= 0.0):
        raise InvalidParameterError(
            f"eta (η) must be finite and > 0 (saturate it at η_min first), got {eta!r}"
        )
    return e


def potential(eta: ArrayLike, k: float, eta_lim: float) -> NDArray[np.float64] | float:
    """Repulsive potential U_{L,O} = k/2 (1/η − 1/η_lim)² inside η_lim, 0 outside (§IV-A).

    Args:
        eta: Distance η_{L,O} > 0 [m], scalar or array.
        k: Gain k_{L,O} > 0.
        eta_lim: Range of influence η_lim > 0 [m].

    Returns:
        U, same shape as ``eta`` (a float for a scalar).
    """
    e = _eta(eta)
    k, lim = positive(k, "k"), positive(eta_lim, "eta_lim")
    u = np.where(e <= lim, 0.5 * k * (1.0 / e - 1.0 / lim) ** 2, 0.0)
    return float(u) if u.ndim == 0 else u


def potential_gradient_scale(
    eta: ArrayLike, k: float, eta_lim: float
) -> NDArray[np.float64] | float:
    """Scalar s with ∇U_{L,O} = s · ∇η_{L,O}: s = −k/η² (1/η − 1/η_lim) inside η_lim, else 0.

    This is dU/dη of :func:`potential`; s ≤ 0, so ∇U points towards smaller distances and
    the null-space term α W⁻¹ σ of eq 14 with the paper's α = −10⁻² < 0 moves along +∇η,
    away from the obstacle.

    Args:
        eta: Distance η_{L,O} > 0 [m], scalar or array.
        k: Gain k_{L,O} > 0.
        eta_lim: Range of influence η_lim > 0 [m].
    """
    e = _eta(eta)
    k, lim = positive(k, "k"), positive(eta_lim, "eta_lim")
    s = np.where(e <= lim, -k / e**2 * (1.0 / e - 1.0 / lim), 0.0)
    return float(s) if s.ndim == 0 else s
