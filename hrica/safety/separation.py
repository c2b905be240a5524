r"""The per-pair formulas of speed and separation monitoring (ISO/TS 15066 §5.5.4).

Vectorised over the n_l × n_o link–obstacle pairs (row-major, pair i n_o + k: link i,
obstacle k). These numpy functions are the definitions; with :mod:`hrica.fast` on, the
compiled path of :class:`~hrica.safety.SpeedSeparationMonitor` runs them compiled from this
source by Numba (:mod:`hrica.safety._kernels`; ``pair_terms`` and ``pair_table``, whose
numpy calls Numba lacks, as loops tested equal to them). ``np.maximum(x, 0.0)`` is
max(x, 0); no NaN reaches them (the distances are checked).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = [
    "admissible",
    "allowed_scales",
    "allowed_speed",
    "pair_speeds",
    "pair_table",
    "pair_terms",
    "protective_distances",
    "qp_bounds",
    "report",
    "stop_time",
    "verified_candidate",
]


def pair_speeds(w, n_pairs: int, free_bound, radii) -> NDArray[np.float64]:
    """v_r of every pair, (n_pairs,) [m/s], from w = stack u (:class:`_Pairs`): −∇ηᵀu of a pair
    within η_lim, the link speed bound of a free pair (its link's ``free_bound`` slot).

    Over a segment the norm of the affine point velocity is largest at an end; a capsule's
    surface adds at most ‖ω‖ r: bound = max(‖v_end0‖, ‖v_end1‖) + ‖ω‖ r, from the 9
    velocities (two ends, ω) of each free link in w[n_pairs:].
    """
    v = -w[:n_pairs]
    if radii.size:
        x = w[n_pairs:].reshape(-1, 9)
        n0 = np.sqrt(x[:, 0] * x[:, 0] + x[:, 1] * x[:, 1] + x[:, 2] * x[:, 2])
        n1 = np.sqrt(x[:, 3] * x[:, 3] + x[:, 4] * x[:, 4] + x[:, 5] * x[:, 5])
        n2 = np.sqrt(x[:, 6] * x[:, 6] + x[:, 7] * x[:, 7] + x[:, 8] * x[:, 8])
        bound = np.maximum(n0, n1) + n2 * radii
        free = free_bound >= 0
        v[free] = bound[free_bound[free]]
    return v


def allowed_scales(a0, v_h, v, tau: float, t_r: float) -> NDArray[np.float64]:
    """s* of pairs with speeds s v̄_r and stop time s τ̄ (the quadratic; inf: no constraint).

    ``a0`` = v_h T_r + C + Z_d + Z_r − S, the constant coefficient (command-independent): a
    pair that retreats (v̄_r ≤ 0) has s* = inf, one with S ≤ S_p at rest (a0 ≥ 0) s* = 0.
    """
    a2 = 0.5 * v * tau
    a1 = v_h * tau + v * t_r
    disc = a1 * a1 - 4.0 * a2 * a0
    den = a1 + np.sqrt(np.maximum(disc, 0.0))
    pos = den > 0
    s = np.where(pos, -2.0 * a0 / np.where(pos, den, 1.0), np.inf)
    s[a0 >= 0] = 0.0
    s[~(v > 0)] = np.inf
    return s


def allowed_speed(sep, v_h, margin, t_stop: float, t_r: float) -> NDArray[np.float64]:
    """v_a(T): the largest v_r ≥ 0 with S ≥ S_p at T_s = T [m/s] (0: retreat only)."""
    t = t_r + t_stop
    den = t_r + 0.5 * t_stop
    x = sep - v_h * t - margin
    if den <= 0:
        return np.where(x >= 0, np.inf, 0.0)
    return np.maximum(x / den, 0.0)


def protective_distances(v_h, margin, v, t_s: float, t_r: float) -> NDArray[np.float64]:
    """S_p for speeds v_r [m/s] toward the obstacle and a stop time T_s [s] [m]."""
    t, k = t_r + t_s, t_r + 0.5 * t_s
    return v_h * t + np.maximum(v, 0.0) * k + margin


def pair_terms(D, within, eta_lim: float, vh_o, margin_o, t_r: float) -> tuple:
    """The command-independent terms of every pair (row-major, pair i n_o + k: link i,
    obstacle k): S (η_lim for a free pair) [m], v_h [m/s], the margin [m],
    a0 = v_h T_r + margin − S [m], the slot of a free pair's link among the links with a free
    pair (−1: within η_lim), each (P,); and which links have a free pair, (n_l,).

    ``D``, ``within``: the distances and their mask, (n_l, n_o); ``vh_o``, ``margin_o``: v_h and
    the margin of each obstacle, (n_o,).
    """
    n_l, n_o = D.shape
    flat = within.ravel()
    v_h = np.tile(vh_o, n_l)
    margin = np.tile(margin_o, n_l)
    sep = np.where(flat, D.ravel(), eta_lim)
    a0 = v_h * t_r + margin - sep
    has_free = ~within.all(axis=1)
    slot = np.cumsum(has_free) - 1
    free_bound = np.where(flat, -1, np.repeat(slot, n_o)).astype(np.intp)
    return sep, v_h, margin, a0, free_bound, has_free


def stop_time(u, inv_a) -> float:
    """T_s = max_i |u_i| / a_i [s] (``inv_a`` = 1/a_i; 0 for n = 0)."""
    return float((np.abs(u) * inv_a).max()) if u.size else 0.0


def qp_bounds(sep, v_h, margin, t_bound: float, t_r: float, vmax, a, tol: float) -> tuple:
    """The right-hand sides of the directional QP for the stop-time bound T = ``t_bound``:
    b = max(v_a(T) − tol, 0) of the pairs within η_lim (rows ``tol`` inside v_a and ≥ 0, so
    that u = 0 is feasible), the box −c ≤ u ≤ c with c = min(θ̇_max, a T): (b, −c, c)."""
    w = allowed_speed(sep, v_h, margin, t_bound, t_r)
    cap = np.minimum(vmax, a * t_bound)
    return np.maximum(w - tol, 0.0), -cap, cap


def report(u, inv_a, sep, v_h, margin, v_r, t_r: float) -> tuple:
    """The command-dependent part of :class:`SSMResult` at u with speeds v_r: T_s, S_p of
    every pair, the pair with the least S − S_p (the first) and v_a(T_s) of every pair."""
    t_s = stop_time(u, inv_a)
    protective = protective_distances(v_h, margin, v_r, t_s, t_r)
    j = int(np.argmin(sep - protective))
    return t_s, protective, j, allowed_speed(sep, v_h, margin, t_s, t_r)


def pair_table(D, within, eta_lim: float, vh_o, margin_o, t_r: float, gradients) -> tuple:
    """:func:`pair_terms` and their split into the pairs within η_lim and the free ones: the
    terms of :func:`pair_terms`, then the within pairs' indices, rows −∇ηᵀ (m, n) and
    (S, v_h, margin), the free pairs' indices and (a0, v_h), and min S [m] (row-major;
    ``gradients`` (n_l, n_o, n))."""
    sep, v_h, margin, a0, free_bound, has_free = pair_terms(D, within, eta_lim, vh_o, margin_o, t_r)
    n_l, n_o = D.shape
    flat = within.ravel()
    within_idx = np.flatnonzero(flat)
    rows = -gradients.reshape(n_l * n_o, -1)[within_idx]
    free_idx = np.flatnonzero(~flat)
    return (
        sep, v_h, margin, a0, free_bound, has_free, within_idx, rows,
        sep[within_idx], v_h[within_idx], margin[within_idx], free_idx, a0[free_idx],
        v_h[free_idx], float(sep.min()),
    )  # fmt: skip


def admissible(v_h, margin, v, t_s: float, t_r: float, sep, tol: float) -> bool:
    """True if every pair retreats (v_r ≤ ``tol``) or keeps S ≥ S_p(v_r, T_s)."""
    return bool(((v <= tol) | (protective_distances(v_h, margin, v, t_s, t_r) <= sep)).all())


def verified_candidate(
    u,
    lo,
    cap,
    stack,
    n_pairs: int,
    free_bound,
    radii,
    free_idx,
    a0_f,
    vh_f,
    inv_a,
    t_r: float,
    v_h,
    margin,
    sep,
    vmax,
    tol: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """A QP point u of :meth:`SpeedSeparationMonitor.compute` as a candidate: clipped into
    its box [lo, cap]; scaled by the free pairs' σ = min s* (< 1: u ← max(σ, 0)(1 − 10⁻⁹) u, a
    scale keeps every row of the QP); then verified — |u| ≤ θ̇_max and every pair retreats
    (v_r ≤ ``tol``) or keeps S ≥ S_p at its own v_r and T_s. Returns (u, v_r, verified)."""
    x = np.minimum(np.maximum(u, lo), cap)  # = np.clip, without its overhead
    v = pair_speeds(stack @ x, n_pairs, free_bound, radii)
    if free_idx.size:
        s = allowed_scales(a0_f, vh_f, v[free_idx], float((np.abs(x) * inv_a).max()), t_r)
        sigma = float(s.min())
        if sigma < 1.0:
            x = max(sigma, 0.0) * (1.0 - 1e-9) * x
            v = pair_speeds(stack @ x, n_pairs, free_bound, radii)
    if not (np.abs(x) <= vmax).all():  # also False for NaN
        return x, v, False
    ok = admissible(v_h, margin, v, float((np.abs(x) * inv_a).max()), t_r, sep, tol)
    return x, v, ok
