r"""The paper's Cartesian control laws (§III-B, §III-C, §III-D, eqs 10–15, 22)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .quaternion import quaternion_conjugate, quaternion_product

__all__ = [
    "null_space_term",
    "orientation_error",
    "orientation_law",
    "position_error",
    "position_law",
]


def position_error(p_d: ArrayLike, p: ArrayLike) -> NDArray[np.float64]:
    """e_p = p_d − p, eq 10, shape (3,) [m]."""
    return np.asarray(p_d, dtype=float) - np.asarray(p, dtype=float)


def position_law(
    e_p: ArrayLike, kp: float, pdot_d: ArrayLike, f_r: ArrayLike | None = None
) -> NDArray[np.float64]:
    r"""v_p = K_p e_p + ṗ_d (eq 11), plus the end-effector repulsion f_r (eq 22), shape (3,) [m/s].

    With θ̇ = u and J J_w^† = I, ṗ = v_p, so ė_p + K_p e_p = f_r: without obstacles the error
    decays as exp(−K_p t).
    """
    v = kp * np.asarray(e_p, dtype=float) + np.asarray(pdot_d, dtype=float)
    if f_r is not None:
        v = v + np.asarray(f_r, dtype=float)
    return v


def orientation_error(q: ArrayLike, q_d: ArrayLike) -> NDArray[np.float64]:
    r"""Unit-quaternion orientation error e_q = q ∗ q_d⁻¹ (§III-C), shape (4,).

    It is the quaternion of R_q = R R_dᵀ (eq 12), returned with e_qs ≥ 0 (q and −q are the same
    rotation; the sign choice makes the controller turn the short way). e_q = [1, 0] iff R = R_d;
    ‖e_qv‖ = sin(θ/2) for an error of θ about some axis.
    """
    e = quaternion_product(q, quaternion_conjugate(q_d))
    return -e if e[0] < 0 else e


def orientation_law(e_q: ArrayLike, ko: float, omega_d: ArrayLike) -> NDArray[np.float64]:
    r"""Angular velocity command v_o, eq 13, shape (3,) [rad/s].

    For R = Rot(k, θ) R_d the paper's error e_q = q ∗ q_d⁻¹ has e_qv = sin(θ/2) k, the axis that
    *increases* the error; the paper writes v_o = K_o e_qv + ω_d with the error read the other
    way round (q_d ∗ q⁻¹, as in Siciliano et al. 2009 §3.7.3). We keep the paper's e_q and
    write the law with the sign that converges:

    .. math:: v_o = -K_o\, e_{qv} + \omega_d

    With ω = v_o the error then obeys d/dt ‖e_qv‖ < 0 away from θ = π (almost global stability).
    """
    e_q = np.asarray(e_q, dtype=float)
    return -ko * e_q[1:] + np.asarray(omega_d, dtype=float)


def null_space_term(
    J: ArrayLike, J_w_pinv: ArrayLike, w: ArrayLike, sigma: ArrayLike, alpha: float
) -> NDArray[np.float64]:
    r"""Homogeneous solution α (I − J_w^† J) W⁻¹ σ of eq 14, shape (n,) [rad/s].

    μ = W⁻¹ σ (rather than σ alone) keeps a joint near its limit from oscillating [15]; the
    projector I − J_w^† J keeps the end-effector velocity J u unchanged.

    Args:
        J: Task Jacobian, shape (m, n).
        J_w_pinv: J_w^†, shape (n, m).
        w: Diagonal of W, shape (n,) (``inf`` allowed).
        sigma: σ, the gradient of the secondary objective (eq 15), shape (n,).
        alpha: α; the paper uses α = −10⁻² with σ = Σ ∇U (eq 16), i.e. descent on U.
    """
    J = np.asarray(J, dtype=float)
    P = np.asarray(J_w_pinv, dtype=float)
    mu = np.asarray(sigma, dtype=float) / np.asarray(w, dtype=float)  # W⁻¹σ; w > 0
    return alpha * (mu - P @ (J @ mu))
