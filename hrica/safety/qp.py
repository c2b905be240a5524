r"""Weighted projection of a joint command onto a polytope, solved by DAQP (a proven QP solver).

.. math::
    u^\star = \arg\min_u \tfrac12 (u - \bar u)^\top W (u - \bar u)
    \quad\text{s.t.}\quad A u \le b,\quad \ell \le u \le h

with W = diag(w) ≻ 0, shape (n,), A shape (m, n), and ℓ ≤ 0 ≤ h. The rows are split into
**hard** rows (always kept, b ≥ 0) and **soft** rows (relaxed if need be). Every row with
b ≥ 0 contains u = 0, so only soft rows with b < 0 (a required retreat) can make the set
empty.
Then the command is the **least-relaxed** one: every negative soft bound is moved toward 0 by
the same fraction λ,

.. math::
    b_j(\lambda) = b_j + \lambda \max(-b_j, 0), \qquad
    \lambda^\star = \min\{\lambda \in [0, 1] : \text{the set is non-empty}\},

found by bisection (6 steps: λ* to 1/64; λ = 1 always feasible, it contains u = 0). Each
pair still separates at (1 − λ*) of its required speed, in its own direction; a relaxed
bound never passes 0 (so "never approach" rows hold), and the hard rows hold. If DAQP fails
even at λ = 1 (a degenerate cone of more than n rows through u = 0 at its 10⁻⁹ tolerance), the
command is u = 0 (``"failed"``), which is inside every row at λ = 1.

Why not slacks with a large weight: on degenerate instances (tens of nearly parallel rows of
several obstacles around one link) DAQP reported the slack problem infeasible although it is
feasible by construction (measured on ``tests/test_safety_evasion.py`` instances); every
problem solved here contains a known feasible point. Why not a ramped stop: a stop keeps every
link where it is, so it gives up every required retreat entirely (λ = 1), while λ* < 1 keeps
what the geometry allows.

Solver: DAQP (Arnström, Bemporad & Axehill, "A dual active-set solver for embedded quadratic
programming using recursive LDLᵀ updates", IEEE TAC 67(8), 2022), a dual active-set method
that ends at a KKT point (no tolerance-limited iterate as an ADMM or interior-point method
gives). Chosen over ProxQP (proxsuite) after the benchmark of ``hrica bench avoidance`` (QP
rows) on problems of this shape (n = 8, up to ≈ 60 rows, 500 Hz): DAQP is faster per solve
*without* warm start than ProxQP warm-started, and its optimum is exact where ProxQP's
"solved" point was up to 3·10⁻⁴ rad/s off at ε_abs = 10⁻⁹ (and once called a feasible
problem infeasible) on the SSM's QPs (``tests/test_safety_ssm_frozen.py``).
"""

from __future__ import annotations

from typing import NamedTuple

import daqp
import numpy as np
from numpy.typing import NDArray

from .. import fast
from . import _daqp
from ._kernels import KERNELS as _KERNELS

__all__ = ["QPSolution", "WeightedProjection", "project_weighted"]

_INF = 1e30  # DAQP's "no bound" (its own default is ±1e30)
#: DAQP's feasibility tolerance on the rows (its default 1e-6 let an approach of 7e-7 m/s
#: through on a contact row): rows hold to 1e-9 [m/s or rad/s].
_PRIMAL_TOL = 1e-9
#: DAQP exit flags: 1 optimal, 2 optimal with a soft row violated, -1 infeasible,
#: -2 cycling, -3 unbounded, -4 iteration limit, -5 non-convex, -6 initial point infeasible.
_OPTIMAL = (1, 2)
_SETTINGS = _daqp.settings(_PRIMAL_TOL)
_STATUS = ("optimal", "relaxed", "failed")


#: A row is active when |A u − b| ≤ this at u* [m/s or rad/s].
_ACTIVE_TOL = 1e-9


def _optimum(x, flag: int, lower, upper) -> NDArray[np.float64] | None:
    """DAQP's point clipped into the box (its round-off there), or None if it gave no optimum
    or a non-finite one."""
    if flag not in _OPTIMAL or not np.isfinite(x).all():
        return None
    return np.minimum(np.maximum(x, lower), upper)


class QPSolution(NamedTuple):
    """The result of :meth:`WeightedProjection.solve`.

    Attributes:
        u: The command u*, shape (n,) [rad/s].
        status: ``"optimal"`` (every row kept), ``"relaxed"`` (the negative soft bounds
            relaxed by the fraction ``relaxation``) or ``"failed"`` (the solver gave no
            optimum even at λ = 1; u is then 0, inside every row with b ≥ 0).
        slack: Violation of each row at u*, max(A u − b, 0), shape (m,) (of the rows as given:
            a relaxed soft row shows how far it was relaxed).
        active: Rows at the bound that u* was solved for (|A u − b_λ| ≤ 1e-9, b_λ =
            ``bound``), shape (m,) bool.
        iterations: DAQP's active-set iterations (all solves).
        relaxation: λ* (0 when optimal).
        bound: b_λ, the bounds u* was solved for, shape (m,): b, or for a relaxed solution
            b + λ* max(−b, 0) on the soft rows (module docstring); None only from code that
            builds a QPSolution itself.
    """

    u: NDArray[np.float64]
    status: str
    slack: NDArray[np.float64]
    active: NDArray[np.bool_]
    iterations: int
    relaxation: float = 0.0
    bound: NDArray[np.float64] | None = None


class WeightedProjection:
    """The projection of the module docstring for a fixed W = diag(w) (cached H and flags:
    one instance per control loop).

    Args:
        weights: w, shape (n,), > 0.
    """

    def __init__(self, weights: NDArray[np.float64]) -> None:
        self.weights = np.asarray(weights, dtype=np.float64)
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
        if fast.enabled() and _KERNELS and _daqp.available():  # the same, in one call
            x, code, slack, active, it, lam, bound = _KERNELS["projection"](
                self._H, self.weights, u_bar, np.ascontiguousarray(A), b, lower, upper,
                np.zeros(len(b), bool) if soft is None else soft, _daqp.FUNCTION, _SETTINGS,
                _ACTIVE_TOL,
            )  # fmt: skip
            return QPSolution(x, _STATUS[code], slack, active, it, lam, bound)
        n = u_bar.size
        m = len(b)
        f = -self.weights * u_bar
        bl = np.concatenate((lower, self._minus_inf(m)))
        x, flag, it = self._solve(f, A, b, lower, upper, bl)
        status, lam, bound = "optimal", 0.0, b
        if flag not in _OPTIMAL and m and soft is not None:
            need = np.where(soft & (b < 0.0), -b, 0.0)
            if need.any():
                x, flag, it2, lam = self._relaxed(f, A, b, need, lower, upper, bl)
                it += it2
                status, bound = "relaxed", b + lam * need  # the bounds that x was solved for
        x = _optimum(x, flag, lower, upper)
        if x is None:
            x = np.zeros(n)
            status = "failed"
        if m:
            r = A @ x
            return QPSolution(
                x, status, np.maximum(r - b, 0.0), np.abs(r - bound) <= _ACTIVE_TOL, it, lam,
                bound,
            )  # fmt: skip
        e = np.zeros(0)
        return QPSolution(x, status, e, np.zeros(0, dtype=bool), it, lam, e)

    def solve_point(
        self,
        u_bar: NDArray[np.float64],
        A: NDArray[np.float64],
        b: NDArray[np.float64],
        lower: NDArray[np.float64],
        upper: NDArray[np.float64],
    ) -> NDArray[np.float64] | None:
        """u* of :meth:`solve` without soft rows, or None where :meth:`solve` says
        ``"failed"`` (no report: the SSM's candidates need the point only)."""
        bl = np.concatenate((lower, self._minus_inf(len(b))))
        x, flag, _ = self._solve(-self.weights * u_bar, A, b, lower, upper, bl)
        return _optimum(x, flag, lower, upper)

    def _solve(self, f, A, b, lower, upper, bl):
        if fast.enabled() and _KERNELS and _daqp.available():
            return _KERNELS["daqp_box"](
                self._H, f, np.ascontiguousarray(A), b, lower, upper, _daqp.FUNCTION, _SETTINGS
            )
        bu = np.concatenate((upper, b))
        x, _, flag, info = daqp.solve(
            self._H, f, A, bu, bl, self._flags(bu.size), primal_tol=_PRIMAL_TOL
        )
        return x, int(flag), int(info["iterations"])

    def _relaxed(self, f, A, b, need, lower, upper, bl, steps: int = 6):
        """Bisection on λ (module docstring): the solution at the smallest feasible λ found."""
        x, flag, it = self._solve(f, A, b + need, lower, upper, bl)
        lo_l, hi_l = 0.0, 1.0
        for _ in range(steps):
            mid = 0.5 * (lo_l + hi_l)
            xm, fm, im = self._solve(f, A, b + mid * need, lower, upper, bl)
            it += im
            if fm in _OPTIMAL:
                x, flag, hi_l = xm, fm, mid
            else:
                lo_l = mid
        return x, flag, it, hi_l


def project_weighted(
    u_bar: NDArray[np.float64],
    weights: NDArray[np.float64],
    A: NDArray[np.float64],
    b: NDArray[np.float64],
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    soft: NDArray[np.bool_] | None = None,
) -> QPSolution:
    """The command of the module docstring (:meth:`WeightedProjection.solve` of a one-off
    instance; inputs are trusted: finite, consistent shapes).

    Args:
        u_bar: ū, shape (n,).
        weights: w, the diagonal of W, shape (n,), > 0.
        A: Rows, shape (m, n).
        b: Bounds, shape (m,).
        lower, upper: ℓ, h, shape (n,), ℓ ≤ 0 ≤ h.
        soft: Rows that may be relaxed, shape (m,) bool (default: none).
    """
    return WeightedProjection(weights).solve(u_bar, A, b, lower, upper, soft)
