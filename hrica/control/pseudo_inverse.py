r"""The joint-limit-weighted pseudo-inverse J_w^† (paper eq 7), damped near singularities."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import lapack

from ..exceptions import InvalidParameterError

__all__ = ["WeightedPseudoInverse", "damped_weighted_pseudo_inverse", "weighted_pseudo_inverse"]


def _inverse_weights(J: NDArray[np.float64], w: ArrayLike) -> NDArray[np.float64]:
    w = np.asarray(w, dtype=float)
    if J.ndim != 2 or w.shape != (J.shape[1],):
        raise InvalidParameterError(
            f"J must be (m, n) and w (n,): got J {J.shape} and w {np.shape(w)}"
        )
    if not (w > 0).all():  # also catches NaN
        raise InvalidParameterError(f"weights must be > 0 (inf allowed), got {w.tolist()}")
    return 1.0 / w  # 1/inf = 0: a joint at its limit takes no part


def weighted_pseudo_inverse(J: ArrayLike, w: ArrayLike) -> NDArray[np.float64]:
    r"""J_w^† = W⁻¹ Jᵀ (J W⁻¹ Jᵀ)⁻¹, eq 7, shape (n, m).

    With ``w`` the diagonal of W (eq 8). ``J @ J_w^† = I`` wherever J W⁻¹ Jᵀ is invertible; at a
    singular configuration use :func:`damped_weighted_pseudo_inverse`.

    Args:
        J: Jacobian, shape (m, n), m ≤ n.
        w: Diagonal of W, shape (n,), entries ≥ 1 (``inf`` for a joint at its limit).
    """
    J = np.asarray(J, dtype=float)
    w_inv = _inverse_weights(J, w)
    JWi = J * w_inv  # J W⁻¹
    A = JWi @ J.T
    return np.linalg.solve(A, JWi).T


class WeightedPseudoInverse(NamedTuple):
    """A damped weighted pseudo-inverse and how it was obtained.

    Attributes:
        matrix: J_w^†, shape (n, m).
        damping: λ² added to J W⁻¹ Jᵀ (0 away from singularities).
        sigma_min: Smallest singular value of J W^{-1/2}.
    """

    matrix: NDArray[np.float64]
    damping: float
    sigma_min: float


def damped_weighted_pseudo_inverse(
    J: ArrayLike, w: ArrayLike, epsilon: float = 0.04, lambda_max: float = 0.05
) -> WeightedPseudoInverse:
    r"""J_w^† = W⁻¹ Jᵀ (J W⁻¹ Jᵀ + λ² I)⁻¹ with variable damping near singularities.

    λ² = 0 while the smallest singular value σ_min of J W^{-1/2} is ≥ ε (exactly eq 7); below
    it λ² = (1 − (σ_min/ε)²) λ_max² (Nakamura & Hanafusa 1986; Chiaverini 1997), which
    bounds the joint speeds at a singularity at the cost of a small task error there.

    Args:
        J: Jacobian, shape (m, n).
        w: Diagonal of W, shape (n,).
        epsilon: ε, the size of the singular region [σ units; 0.04 for J in m/rad].
        lambda_max: λ_max, the damping at the singularity.

    Computed as σ_min² = λ_min(J W⁻¹ Jᵀ) (LAPACK ``dsyev``, eigenvalues only) and
    J_w^† = Xᵀ with (J W⁻¹ Jᵀ + λ² I) X = J W⁻¹ solved by Cholesky (``dposv``); an exactly
    singular, undamped J W⁻¹ Jᵀ goes through its eigendecomposition with the eigenvalues
    floored at the smallest positive double (finite, very large entries).
    """
    J = np.asarray(J, dtype=float)
    return _damped(J, J * _inverse_weights(J, w), epsilon, lambda_max)


def _damped(
    J: NDArray[np.float64], JWi: NDArray[np.float64], epsilon: float, lambda_max: float
) -> WeightedPseudoInverse:
    """:func:`damped_weighted_pseudo_inverse` from J and J W⁻¹ (inputs already checked)."""
    A = JWi @ J.T
    # σ_min² = λ_min(A): LAPACK dsyev without eigenvectors (numpy.linalg.eigvalsh costs more
    # for a 6x6 matrix), then (A + λ² I) X = J W⁻¹ by Cholesky (dposv): J_w^† = Xᵀ
    lam, _, info = lapack.dsyev(A, compute_v=0)
    if info != 0 or not all(map(math.isfinite, lam.tolist())):
        raise InvalidParameterError(f"J W⁻¹ Jᵀ could not be decomposed (J finite? info={info})")
    lam_min = float(lam[0])
    sigma_min = math.sqrt(max(lam_min, 0.0))
    lam2 = 0.0
    if sigma_min < epsilon:
        lam2 = (1.0 - (sigma_min / epsilon) ** 2) * lambda_max**2
    if lam_min + lam2 > 0.0:
        if lam2 != 0.0:
            A.flat[:: A.shape[0] + 1] += lam2
        _, X, info = _posv(A, JWi)
        if info == 0:
            return WeightedPseudoInverse(X.T, lam2, sigma_min)
    # singular without damping (or Cholesky failed): A = V Λ Vᵀ, (A + λ² I)⁻¹ = V (Λ + λ² I)⁻¹ Vᵀ
    # with the eigenvalues floored at the smallest positive double
    lam, V, info = lapack.dsyev(JWi @ J.T)
    if info != 0 or not np.isfinite(lam).all():
        raise InvalidParameterError(f"J W⁻¹ Jᵀ could not be decomposed (J finite? info={info})")
    d = np.maximum(lam + lam2, np.finfo(float).tiny)
    A_inv = (V / d) @ V.T
    return WeightedPseudoInverse(JWi.T @ A_inv, lam2, sigma_min)


_posv = lapack.dposv
