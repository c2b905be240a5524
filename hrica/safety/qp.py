r"""Weighted projection of a joint command onto a polytope, solved by DAQP (a proven QP solver).

.. math::
    u^\star = \arg\min_u \tfrac12 (u - \bar u)^\top W (u - \bar u)
    \quad\text{s.t.}\quad A u \le b,\quad \ell \le u \le h

with W = diag(w) ≻ 0, shape (n,), A shape (m, n). The rows are split into **hard** rows (always
kept) and **soft** rows (kept if possible). When the hard and soft rows together are empty, the
least-violating command is returned: slacks s ≥ 0, one per soft row,

.. math::
    \min_{u, s} \tfrac12 (u - \bar u)^\top W (u - \bar u) + \tfrac{\rho}{2} \lVert s \rVert^2
    \quad\text{s.t.}\quad A_{hard} u \le b_{hard},\ A_{soft} u - s \le b_{soft},\ \ell \le u \le h,

which is feasible whenever the hard rows and the box are (the caller makes them so: they contain
u = 0). ρ (``slack_weight``) ≫ max w makes the violation as small as the hard rows allow.

Solver: DAQP (Arnström, Bemporad & Axehill, "A dual active-set solver for embedded quadratic
programming using recursive LDLᵀ updates", IEEE TAC 67(8), 2022), a dual active-set method
that ends at an exact KKT point (no tolerance-limited iterate as an ADMM or interior-point
method gives). Chosen over ProxQP (proxsuite) after the benchmark of ``hrica bench
avoidance`` (QP rows) on problems of this shape (n = 8, up to ≈ 60 rows, 500 Hz): DAQP is
several times faster per solve *without* warm start than ProxQP warm-started, and its optimum
is exact where ProxQP's is within its ε_abs.
"""

from __future__ import annotations

from typing import NamedTuple

import daqp
import numpy as np
from numpy.typing import NDArray

__all__ = ["QPSolution", "project_weighted"]

_INF = 1e30  # DAQP's "no bound" (its own default is ±1e30)
#: DAQP exit flags: 1 optimal, 2 optimal with a soft row violated, -1 infeasible,
#: -2 cycling, -3 unbounded, -4 iteration limit, -5 non-convex, -6 initial point infeasible.
_OPTIMAL = (1, 2)


class QPSolution(NamedTuple):
    """The result of :func:`project_weighted`.

    Attributes:
        u: The command u*, shape (n,) [rad/s].
        status: ``"optimal"`` (every row kept), ``"relaxed"`` (soft rows violated by the
            least amount: the slack problem) or ``"failed"`` (the solver gave no optimum; u is
            then 0, the caller's safe command).
        slack: Violation of each row at u*, max(A u − b, 0), shape (m,) [rad/s or m/s].
        active: Rows at their bound at u* (|A u − b| ≤ 1e-9), shape (m,) bool.
        iterations: DAQP's active-set iterations (both solves when relaxed).
    """

    u: NDArray[np.float64]
    status: str
    slack: NDArray[np.float64]
    active: NDArray[np.bool_]
    iterations: int


def _solve(H, f, A, bu, bl):
    x, _, flag, info = daqp.solve(H, f, A, bu, bl, np.zeros(bu.size, dtype=np.int32))
    return x, int(flag), int(info["iterations"])


def project_weighted(
    u_bar: NDArray[np.float64],
    weights: NDArray[np.float64],
    A: NDArray[np.float64],
    b: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    soft: NDArray[np.bool_] | None = None,
    slack_weight: float = 1e6,
) -> QPSolution:
    """The command of the module docstring (inputs are trusted: finite, consistent shapes).

    Args:
        u_bar: ū, shape (n,).
        weights: w, the diagonal of W, shape (n,), > 0.
        A: Rows, shape (m, n).
        b: Bounds, shape (m,).
        lower, upper: ℓ, h, shape (n,), ℓ ≤ 0 ≤ h.
        soft: Rows that may be violated, shape (m,) bool (default: none).
        slack_weight: ρ of the slack problem.
    """
    n = u_bar.size
    m = len(b)
    H = np.diag(weights)
    f = -weights * u_bar
    b = np.minimum(b, _INF)
    bu = np.concatenate((upper, b))
    bl = np.concatenate((lower, np.full(m, -_INF)))
    x, flag, it = _solve(H, f, A if m else np.zeros((0, n)), bu, bl)
    status = "optimal"
    if flag not in _OPTIMAL and m and soft is not None and soft.any():
        idx = np.flatnonzero(soft)
        k = idx.size
        Hs = np.zeros((n + k, n + k))
        Hs[:n, :n] = H
        Hs[n:, n:] = slack_weight * np.eye(k)
        As = np.zeros((m, n + k))
        As[:, :n] = A
        As[idx, n + np.arange(k)] = -1.0
        fs = np.concatenate((f, np.zeros(k)))
        bus = np.concatenate((upper, np.full(k, _INF), b))
        bls = np.concatenate((lower, np.zeros(k), np.full(m, -_INF)))
        xs, flag, it2 = _solve(Hs, fs, As, bus, bls)
        it += it2
        x = xs[:n]
        status = "relaxed"
    if flag not in _OPTIMAL or not np.isfinite(x).all():
        x = np.zeros(n)
        status = "failed"
    x = np.minimum(np.maximum(x, lower), upper)  # DAQP's round-off on the box
    r = A @ x - b if m else np.zeros(0)
    return QPSolution(x, status, np.maximum(r, 0.0), np.abs(r) <= 1e-9, it)
