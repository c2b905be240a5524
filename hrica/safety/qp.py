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

__all__ = ["QPSolution", "WeightedProjection", "project_weighted"]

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


class WeightedProjection:
    """The projection of the module docstring for a fixed W = diag(w) (cached H and flags:
    one instance per control loop).

    Args:
        weights: w, shape (n,), > 0.
        slack_weight: ρ of the slack problem.
    """

    def __init__(self, weights: NDArray[np.float64], slack_weight: float = 1e6) -> None:
        self.weights = np.asarray(weights, dtype=np.float64)
        self.slack_weight = float(slack_weight)
        self._H = np.diag(self.weights)
        self._sense: dict[int, NDArray[np.int32]] = {}
        self._no_bound: dict[int, NDArray[np.float64]] = {}

    def _flags(self, size: int) -> NDArray[np.int32]:
        s = self._sense.get(size)
        if s is None:
            s = self._sense[size] = np.zeros(size, dtype=np.int32)
        return s

    def _minus_inf(self, size: int) -> NDArray[np.float64]:
        s = self._no_bound.get(size)
        if s is None:
            s = self._no_bound[size] = np.full(size, -_INF)
        return s

    def solve(
        self,
        u_bar: NDArray[np.float64],
        A: NDArray[np.float64],
        b: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
        soft: NDArray[np.bool_] | None = None,
    ) -> QPSolution:
        """u* for ū, rows A u ≤ b (``soft`` may be relaxed) and the box ℓ ≤ u ≤ h (ℓ ≤ 0 ≤ h).

        Inputs are trusted (finite, consistent shapes): the caller builds them.
        """
        n = u_bar.size
        m = len(b)
        H = self._H
        f = -self.weights * u_bar
        b = np.minimum(b, _INF)
        bu = np.concatenate((upper, b))
        bl = np.concatenate((lower, self._minus_inf(m)))
        x, _, flag, info = daqp.solve(H, f, A, bu, bl, self._flags(n + m))
        it = int(info["iterations"])
        status = "optimal"
        if flag not in _OPTIMAL and m and soft is not None and soft.any():
            x, flag, it2 = self._relaxed(f, A, b, lower, upper, soft)
            it += it2
            status = "relaxed"
        if flag not in _OPTIMAL or not np.isfinite(x).all():
            x = np.zeros(n)
            status = "failed"
        x = np.minimum(np.maximum(x, lower), upper)  # DAQP's round-off on the box
        if m:
            r = A @ x - b
            return QPSolution(x, status, np.maximum(r, 0.0), np.abs(r) <= 1e-9, it)
        e = np.zeros(0)
        return QPSolution(x, status, e, np.zeros(0, dtype=bool), it)

    def _relaxed(self, f, A, b, lower, upper, soft):
        """The slack problem: variables (u, s), s ≥ 0 one per soft row."""
        n, m = f.size, len(b)
        idx = np.flatnonzero(soft)
        k = idx.size
        Hs = np.zeros((n + k, n + k))
        Hs[:n, :n] = self._H
        Hs[n:, n:] = self.slack_weight * np.eye(k)
        As = np.zeros((m, n + k))
        As[:, :n] = A
        As[idx, n + np.arange(k)] = -1.0
        fs = np.concatenate((f, np.zeros(k)))
        bus = np.concatenate((upper, np.full(k, _INF), b))
        bls = np.concatenate((lower, np.zeros(k), np.full(m, -_INF)))
        xs, _, flag, info = daqp.solve(Hs, fs, As, bus, bls, np.zeros(bus.size, dtype=np.int32))
        return xs[:n], int(flag), int(info["iterations"])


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
    """The command of the module docstring (:meth:`WeightedProjection.solve` of a one-off
    instance; inputs are trusted: finite, consistent shapes).

    Args:
        u_bar: ū, shape (n,).
        weights: w, the diagonal of W, shape (n,), > 0.
        A: Rows, shape (m, n).
        b: Bounds, shape (m,).
        lower, upper: ℓ, h, shape (n,), ℓ ≤ 0 ≤ h.
        soft: Rows that may be violated, shape (m,) bool (default: none).
        slack_weight: ρ of the slack problem.
    """
    return WeightedProjection(weights, slack_weight).solve(u_bar, A, b, lower, upper, soft)
