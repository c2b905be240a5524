r"""Speed and separation monitoring (ISO/TS 15066:2016 §5.5.4) on top of the paper's controller.

For every link L and obstacle O with separation S = η_{L,O} (the **exact** Coal distance of
:class:`~hrica.avoidance.LinkDistances`) the protective separation distance is

.. math::
    S_p = \underbrace{v_h (T_r + T_s)}_{S_h} + \underbrace{v_r T_r}_{S_r}
          + \underbrace{v_r T_s / 2}_{S_s} + C + Z_d + Z_r

with v_r = −∇η·u = −nᵀ J_p(p_L) u the speed of the witness point p_L toward the obstacle
(n points from the obstacle to the link, so this is dη/dt with the sign flipped) and
T_s = max_i |u_i|/a_i the stop time of the uniform ramp of
:class:`~hrica.safety.CommandRamp` (its stopping distance is v_r T_s / 2 = v_r² / (2 a_r) with
a_r = v_r / T_s). A pair is admissible when S ≥ S_p or v_r ≤ 0 (it retreats, see below).

**Which terms apply to which obstacle** (:attr:`~hrica.obstacles.Obstacle.is_human`,
:attr:`~hrica.obstacles.Obstacle.is_sensed`; ‖v_O‖ is the obstacle's tracked or declared
speed):

=====================================  ==================  =====  =====  =====
obstacle                                v_h [m/s]            C      Z_d    Z_r
=====================================  ==================  =====  =====  =====
possibly human (sensed cluster, or      max(v_h, ‖v_O‖)      yes    yes    yes
``human=True``)
sensed, ``human=False``                 ‖v_O‖                yes    yes    yes
known shape, not human (a fixture)      ‖v_O‖ (0: static)    no     no     yes
=====================================  ==================  =====  =====  =====

A fixture cannot walk toward the robot (only its own motion counts), and its geometry is known
exactly, so the sensing terms (C: detection capability, Z_d: sensor noise and octree cells) do
not apply; the robot's own uncertainty Z_r always does. Obstacles beyond the given
``obstacles`` list count as possibly human.

**Uniform scaling** (:meth:`SpeedSeparationMonitor.compute_uniform`, the safe fallback): the
command is scaled, u ← s ū with s ∈ [0, 1]. With v̄_r = −∇η·ū and τ̄ = max_i |ū_i|/a_i, S_p is
a quadratic in s,

.. math::
    \tfrac12 \bar v_r \bar\tau\, s^2 + (v_h \bar\tau + \bar v_r T_r)\, s
    + (v_h T_r + C + Z_d + Z_r - S) \le 0,

and the largest admissible s is its positive root s* = −2c / (b + √(b² − 4ac)) (0 when
c ≥ 0: the separation is already below S_p at rest). The applied scale is the smallest s* over
the pairs, capped at 1. Its flaw: one pair at s* = 0 stops the whole arm, including the
null-space escape that moves the other links (and the same link) away from the person.

**Directional limit** (:meth:`SpeedSeparationMonitor.compute`, the default): limit only the
motion *toward* obstacles — the admissible command closest to ū. For a stop-time bound T [s],
joint speeds |u_i| ≤ a_i T keep T_s ≤ T, and S_p is then affine in v_r, so S ≥ S_p holds for

.. math::
    v_r \le v_{a}(T) = \max\Bigl(0,\ \frac{S - v_h (T_r + T) - C - Z_d - Z_r}{T_r + T/2}\Bigr)
    \quad [m/s]

(v_a = 0 for a pair below S_p at rest: it may only retreat). The command is the solution of
the small QP (n = 8 unknowns, one row per pair within η_lim)

.. math::
    \min_u \tfrac12 \lVert u - \bar u\rVert^2 \quad\text{s.t.}\quad
    -\nabla\eta_{L,O}^\top u \le v_{a,L,O}(T)\ \ \forall (L, O)\ \text{within}, \qquad
    |u_i| \le \min(\dot\theta_{i,max},\ a_i T),

solved by :func:`project_command` (DAQP, a dual active-set solver that ends at a KKT point:
:mod:`hrica.safety.qp`). It is
solved for T = τ̄ and τ̄/4 (:data:`STOP_TIME_FRACTIONS`): at T = τ̄ (a joint at full speed:
T = 0.25 s) v_h T = 0.4 m makes every pair closer than ≈ 0.73 m to a person retreat-only; a
smaller T admits approach but slows every joint (in Experiment 1, T = τ̄/4 gave the closest
command in 69 % of the limited cycles, τ̄ in 19 %, τ̄/2 in 11 %). Free pairs (below) are
not linear in u: their S ≥ S_p is restored by a uniform scale σ ∈ [0, 1] of the QP's
solution (σ keeps every row: a retreat stays a retreat, an approach only slows, T_s only
shrinks). Each candidate is then **verified** with its actual u — v_r of every pair,
T_s = max_i |u_i|/a_i and S_p recomputed — and kept only if every pair satisfies S ≥ S_p or
v_r ≤ 10⁻⁹ m/s (``RETREAT_TOLERANCE``: numerical zero; the QP rows stay that far inside v_a)
and |u| ≤ θ̇_max. The verified candidate closest to ū wins if it is closer than s*ū, so the
result is never farther from ū than uniform scaling, which is also the fallback when no
candidate verifies.

Design choices (document, not ISO text):

* A pair whose witness moves **away** (v_r ≤ 0) does not constrain: the robot may always
  retreat, which is what the paper's avoidance does; stopping it could only let the person
  close in.
* A *free* pair (nothing within the distance cutoff η_lim) is checked at S = η_lim, a lower
  bound, with the largest speed of any point of the link's capsule (endpoint speeds plus
  ‖ω‖ r — the speed of a rigid segment is largest at an end), a bound of v_r.
* v_h of a possibly human obstacle is max(``human_speed``, its tracked speed) (ISO/TS 15066
  allows a measured speed where it is higher).
* The distance of the QP is the Euclidean one in joint space [rad/s]; the reported
  :attr:`SSMResult.scale` is the share of ū kept, ūᵀu/‖ū‖² ∈ [0, 1] (= s for uniform scaling,
  1 only when u = ū, since 0 is admissible).

Defaults (:class:`SSMParameters`) and where they come from:

* v_h = 1.6 m/s — ISO 13855 walking approach speed.
* T_r = 0.104 s — the oldest obstacle data the controller acts on before the watchdog stops it
  (max age 0.1 s = 3 frames at 30 Hz: frame period + one frame of processing latency + margin)
  plus one control period (2 ms) and one period of command latency (2 ms).
* a_i = θ̇_max,i / 0.25 s — chosen (the DIA10 publishes no stopping data, see
  :mod:`hrica.safety.deceleration`).
* C = 0.075 m — intrusion distance: the self-filter margin (0.03 m: points closer to the robot
  are removed as robot) plus the detection capability of a depth camera cluster, √30 pixels of
  a 320×240 Kinect at 2.25 m (7.6 mm pitch) ≈ 0.042 m.
* Z_d = 0.036 m + √3 · 0.02 m = 0.071 m — 3σ of the Kinect v1 axial noise at 2.5 m
  (σ_z = 1.425·10⁻³ z², Khoshelham & Elberink 2012) plus half a disparity step (9 mm), plus the
  octree cell diagonal (2 cm cells, ``coal-facts.md``).
* Z_r = 0.02 m — robot position uncertainty: the DIA10 model is estimated from the SDA10's
  public geometry (encoder error is negligible next to it).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .. import fast
from .._validation import as_vector, positive
from ..avoidance.link_distances import LinkDistances
from ..exceptions import ConfigurationError, InvalidParameterError
from ..obstacles import Obstacle
from ..robots.capsules import segment_of
from ..robots.robot import Robot
from ..state import RobotState
from . import _daqp
from ._kernels import KERNELS as _COMPILED
from .deceleration import DEFAULT_STOP_TIME_S, deceleration_limits
from .qp import _PRIMAL_TOL, WeightedProjection

_LOCAL = pin.ReferenceFrame.LOCAL
#: Approach speeds up to this count as a retreat in the verification [m/s]: the round-off of
#: the QP (≈ 10⁻¹¹ m/s); over T_r + T_s < 0.4 s it moves the link by less than a nanometre.
RETREAT_TOLERANCE = 1e-9
_METHODS = ("directional", "uniform")
#: The stop-time bounds T = f τ̄ for which the QP is solved (the closest verified result wins):
#: a small T lowers S_p (v_h T) and so admits faster approach, but caps |u_i| ≤ a_i T.
STOP_TIME_FRACTIONS = (1.0, 0.25)
_FRACTIONS = np.array(STOP_TIME_FRACTIONS)
_METHOD_NAMES = ("uniform", "fallback", "directional", "nominal")  # codes of ssm_cycle
_SETTINGS = _daqp.settings(_PRIMAL_TOL)  # the DAQP settings of hrica.safety.qp

__all__ = [
    "RETREAT_TOLERANCE",
    "STOP_TIME_FRACTIONS",
    "SSMParameters",
    "SSMResult",
    "SpeedSeparationMonitor",
    "project_command",
]


@dataclass(frozen=True)
class SSMParameters:
    """Terms of S_p (see the module docstring for the source of each default).

    Attributes:
        human_speed: v_h [m/s] (ISO 13855: 1.6 walking, 2.0 for hands within 0.5 m).
        reaction_time: T_r [s]: data age + processing + command latency.
        intrusion: C [m].
        sensor_uncertainty: Sensor part of Z_d [m] (noise, quantisation).
        cell_size: Octree cell size [m]; adds √3 · cell_size to Z_d.
        robot_uncertainty: Z_r [m].
        stop_time: Stop time from full joint speed [s], sets a_i = θ̇_max,i / stop_time.
    """

    human_speed: float = 1.6
    reaction_time: float = 0.104
    intrusion: float = 0.075
    sensor_uncertainty: float = 0.036
    cell_size: float = 0.02
    robot_uncertainty: float = 0.02
    stop_time: float = DEFAULT_STOP_TIME_S

    def __post_init__(self) -> None:
        positive(self.human_speed, "human_speed")
        positive(self.stop_time, "stop_time")
        for name in (
            "reaction_time",
            "intrusion",
            "sensor_uncertainty",
            "cell_size",
            "robot_uncertainty",
        ):
            positive(getattr(self, name), name, allow_zero=True)

    @cached_property
    def z_d(self) -> float:
        """Z_d = sensor uncertainty + √3 · cell size [m]."""
        return self.sensor_uncertainty + np.sqrt(3.0) * self.cell_size

    @cached_property
    def margin(self) -> float:
        """C + Z_d + Z_r [m]: the part of S_p that does not depend on any speed (a person)."""
        return self.intrusion + self.z_d + self.robot_uncertainty

    def obstacle_terms(self, obstacle: Obstacle | None) -> tuple[float, float]:
        """(v_h [m/s], C + Z_d + Z_r or Z_r [m]) of one obstacle (table of the module docstring).

        ``None`` (an obstacle not given) counts as possibly human.
        """
        if obstacle is None:
            return self.human_speed, self.margin
        v = obstacle.velocity
        vx, vy, vz = v.tolist() if type(v) is np.ndarray else (float(c) for c in v)
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        v_h = max(self.human_speed, speed) if obstacle.is_human else speed
        sensed_terms = obstacle.is_human or obstacle.is_sensed
        return v_h, self.margin if sensed_terms else self.robot_uncertainty

    def protective_distance(
        self,
        robot_speed: float,
        stop_time: float,
        human_speed: float | None = None,
        margin: float | None = None,
    ) -> float:
        """S_p [m] for a robot speed v_r [m/s] toward the obstacle and a stop time T_s [s].

        ``human_speed`` (v_h [m/s]) and ``margin`` (the constant terms [m]) default to those
        of a person (see :meth:`obstacle_terms` for other obstacles).
        """
        v_h = self.human_speed if human_speed is None else human_speed
        m = self.margin if margin is None else margin
        v_r = max(float(robot_speed), 0.0)
        t_r = self.reaction_time
        return v_h * (t_r + stop_time) + v_r * t_r + 0.5 * v_r * stop_time + m


class SSMResult(NamedTuple):
    """One :meth:`SpeedSeparationMonitor.compute` (n_l links × n_o obstacles).

    Attributes:
        scale: Share of ū kept, ūᵀu/‖ū‖² ∈ [0, 1] (the scale s of uniform scaling; 1 only when
            u = ū, 1 for ū = 0).
        u: The limited command, shape (n,) [rad/s].
        separation: Smallest separation S over the pairs [m] (inf without obstacles; a free
            pair counts as η_lim).
        protective_distance: S_p of the critical pair at the limited command [m] (0 without
            obstacles).
        critical: (link, obstacle) index of the pair with the least S − S_p, or None.
        directed_speed: v_r of every pair at the limited command, shape (n_l, n_o) [m/s]
            (free pairs: the link speed bound).
        protective: S_p of every pair at the limited command, shape (n_l, n_o) [m].
        allowed: s* of uniform scaling of every pair, shape (n_l, n_o) (inf: the pair does
            not constrain ū).
        stop_time: T_s at the limited command [s].
        method: ``"nominal"`` (ū is admissible, u = ū), ``"directional"`` (the QP),
            ``"uniform"`` (u = sū: asked for, or no closer verified QP command) or
            ``"fallback"`` (uniform because no QP command passed the verification).
        allowed_speed: v_a(T_s) of every pair at the applied stop time, shape (n_l, n_o)
            [m/s] (0: it may only retreat), or None.
    """

    scale: float
    u: NDArray[np.float64]
    separation: float
    protective_distance: float
    critical: tuple[int, int] | None
    directed_speed: NDArray[np.float64]
    protective: NDArray[np.float64]
    allowed: NDArray[np.float64]
    stop_time: float
    method: str = "uniform"
    allowed_speed: NDArray[np.float64] | None = None

    @property
    def limited(self) -> bool:
        """True if the monitor changed the command (s < 1)."""
        return self.scale < 1.0


def project_command(
    u_bar: ArrayLike,
    A: ArrayLike,
    b: ArrayLike,
    lower: ArrayLike,
    upper: ArrayLike,
) -> NDArray[np.float64]:
    r"""The point of {u : A u ≤ b, lower ≤ u ≤ upper} closest to ū (Euclidean).

    min ½‖u − ū‖² s.t. A u ≤ b, lower ≤ u ≤ upper, solved by DAQP
    (:class:`~hrica.safety.qp.WeightedProjection` with W = I), a dual active-set solver that
    ends at a KKT point. Rows of zero norm say only 0 ≤ b and are dropped (the set is empty if
    one of them has b < 0).

    Args:
        u_bar: ū, shape (n,).
        A: Rows of the half-spaces, shape (m, n) (m may be 0).
        b: Right-hand sides, shape (m,).
        lower: Lower bounds, shape (n,) (≤ upper).
        upper: Upper bounds, shape (n,).

    Raises:
        InvalidParameterError: inconsistent shapes, non-finite input, lower > upper, or an
            empty feasible set.
    """
    u_bar = as_vector(u_bar, None, "u_bar", InvalidParameterError)
    n = u_bar.size
    A = np.asarray(A, dtype=np.float64)
    if A.size == 0:
        A = np.zeros((0, n))
    if A.ndim != 2 or A.shape[1] != n:
        raise InvalidParameterError(f"A must have shape (m, {n}), got {A.shape}")
    if not np.isfinite(A).all():
        raise InvalidParameterError("A has non-finite entries")
    b = as_vector(b, A.shape[0], "b", InvalidParameterError) if len(A) else np.zeros(0)
    lo = as_vector(lower, n, "lower", InvalidParameterError)
    hi = as_vector(upper, n, "upper", InvalidParameterError)
    if np.any(lo > hi):
        raise InvalidParameterError(f"lower must be <= upper, got {lo.tolist()} > {hi.tolist()}")
    u = _least_distance_solve(_least_distance_setup(u_bar, A), b, lo, hi)
    if u is None:
        raise InvalidParameterError("the constraints A u <= b, lower <= u <= upper are empty")
    return u


class _LeastDistance(NamedTuple):
    """The ū- and A-dependent part of the QP, shared by every right-hand side (internal: the
    monitor solves one A for several stop-time bounds)."""

    u_bar: NDArray[np.float64]  # (n,)
    keep: NDArray[np.bool_] | None  # rows of A with a non-zero norm (None: all)
    scale: NDArray[np.float64]  # (m,) norms of the kept rows
    C: NDArray[np.float64]  # (m, n): A / scale, rows of unit norm


_PROJECTION: dict[int, WeightedProjection] = {}  # one W = I projection per n (cached H)


def _least_distance_setup(u_bar, A) -> _LeastDistance:
    """Normalise the rows of A once (unit rows: the solver's tolerances are in m/s per unit
    gradient) and drop the zero rows."""
    m = len(A)
    scale = np.sqrt((A * A).sum(axis=1)) if m else np.zeros(0)
    keep = scale > 0
    if keep.all():
        keep = None
    else:  # a zero row: 0 ≤ b is all it says
        A, scale = A[keep], scale[keep]
    return _LeastDistance(u_bar, keep, scale, A / scale[:, None] if len(A) else A)


def _least_distance_solve(ld: _LeastDistance, b, lo, hi) -> NDArray[np.float64] | None:
    """The QP's solution for the rows of ``ld`` and the right-hand side b, lo, hi, or None if
    the set is empty (or DAQP gave no optimum)."""
    if ld.keep is not None:
        if np.any(b[~ld.keep] < 0):
            return None
        b = b[ld.keep]
    n = ld.u_bar.size
    proj = _PROJECTION.get(n)
    if proj is None:
        proj = _PROJECTION[n] = WeightedProjection(np.ones(n))
    return proj.solve_point(ld.u_bar, ld.C, b / ld.scale, lo, hi)


# Per-pair formulas, vectorised over the n_l × n_o pairs (row-major). These numpy functions are
# the definitions; :mod:`hrica.safety._kernels` evaluates each in one compiled loop (the same
# IEEE operations per pair in the same order, so the same numbers) when :mod:`hrica.fast` is
# on — a few to a few tens of pairs, where a dozen numpy calls cost more than the arithmetic.
# ``np.maximum(x, 0.0)`` is max(x, 0); no NaN reaches them (the distances are checked).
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
    s = np.full(a0.shape, np.inf)
    np.divide(-2.0 * a0, den, out=s, where=den > 0)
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


_DEFINITIONS = {
    "verified_candidate": verified_candidate,
    "pair_terms": pair_terms,
    "pair_table": pair_table,
    "stop_time": stop_time,
    "qp_bounds": qp_bounds,
    "report": report,
    "admissible": admissible,
    "pair_speeds": pair_speeds,
    "allowed_scales": allowed_scales,
    "allowed_speed": allowed_speed,
    "protective_distances": protective_distances,
}


def _formulas() -> dict:
    """The compiled kernels when :mod:`hrica.fast` is on (and Numba there), else the numpy
    definitions above."""
    return _COMPILED if fast.enabled() and _COMPILED else _DEFINITIONS


class _Pairs(NamedTuple):
    """The command-independent terms of one call (internal). Arrays are row-major over the
    n_l × n_o pairs; everything here is computed once per call and shared by the uniform
    scale, both stop-time candidates, their verification and the report."""

    shape: tuple[int, int]  # (n_l, n_o)
    sep: NDArray[np.float64]  # (P,) S [m] (η_lim for free pairs)
    v_h: NDArray[np.float64]  # (P,) [m/s]
    margin: NDArray[np.float64]  # (P,) [m]
    a0: NDArray[np.float64]  # (P,) v_h T_r + margin − S [m]
    within_idx: NDArray[np.intp]  # the m pairs within η_lim
    rows: NDArray[np.float64]  # (m, n): −∇ηᵀ of the pairs within η_lim
    free_idx: NDArray[np.intp]  # the free pairs
    free_bound: NDArray[np.intp]  # (P,) per pair: index of its link in the free links, or −1
    radii: NDArray[np.float64]  # (f,) [m] of the free links
    stack: NDArray[np.float64]  # (P + 9 f, n): [∇η of every pair; J of the segment
    #   ends and ω of the f free links] — one product gives every speed of a command
    sep_min: float  # smallest S [m]
    within_terms: tuple  # (S, v_h, margin) of the pairs within η_lim, each (m,)
    free_terms: tuple  # (a0, v_h) of the free pairs, each (f_p,)


def _unpack(fout, iout, m: int, f_l: int, sep_min: float, shape, n: int) -> _Pairs:
    """The :class:`_Pairs` of the compiled ``pair_stack_packed``'s buffers (views)."""
    P = shape[0] * shape[1]
    sep, v_h, margin, a0 = (fout[j * P : (j + 1) * P] for j in range(4))
    rows, within_terms = _within_view(fout, P, m, n)
    o = 4 * P + m * n + 3 * m
    a0_f, vh_f = fout[o : o + P - m], fout[o + P - m : o + 2 * (P - m)]
    o += 2 * (P - m)
    stack = fout[o : o + (P + 9 * f_l) * n].reshape(-1, n)
    o += (P + 9 * f_l) * n
    radii = fout[o : o + f_l]
    free_bound, within_idx, free_idx = iout[:P], iout[P : P + m], iout[P + m : 2 * P]
    return _Pairs(
        shape, sep, v_h, margin, a0, within_idx, rows, free_idx, free_bound, radii, stack,
        sep_min, within_terms, (a0_f, vh_f),
    )  # fmt: skip


def _within_view(fout, P: int, m: int, n: int) -> tuple:
    """The rows −∇ηᵀ (m, n) and (S, v_h, margin) of the m pairs within the cutoff in the
    compiled ``pair_stack_packed``'s float buffer (views)."""
    o = 4 * P + m * n
    return fout[4 * P : o].reshape(m, n), (fout[o : o + m], fout[o + m : o + 2 * m],
                                           fout[o + 2 * m : o + 3 * m])  # fmt: skip


class SpeedSeparationMonitor:
    """Limit a joint command so that every separation stays ≥ S_p (ISO/TS 15066 §5.5.4).

    Args:
        robot: The robot.
        params: The terms of S_p (default :class:`SSMParameters`).
        deceleration: a_i, shape (n,) [rad/s²] (default θ̇_max / ``params.stop_time``).
        method: ``"directional"`` (default: limit only the motion toward obstacles, the QP of
            the module docstring) or ``"uniform"`` (scale the whole command).
    """

    def __init__(
        self,
        robot: Robot,
        params: SSMParameters | None = None,
        deceleration: ArrayLike | None = None,
        method: str = "directional",
    ) -> None:
        self.robot = robot
        self.params = params or SSMParameters()
        if deceleration is None:
            self.deceleration = deceleration_limits(robot, self.params.stop_time)
        else:
            a = as_vector(deceleration, robot.nv, "deceleration", InvalidParameterError)
            if np.any(a <= 0):
                raise InvalidParameterError(f"deceleration limits must be > 0, got {a.tolist()}")
            self.deceleration = a
        if method not in _METHODS:
            raise InvalidParameterError(f"method must be one of {_METHODS}, got {method!r}")
        self.method = method
        self._vmax = np.asarray(robot.velocity_limit, dtype=np.float64)
        self._inv_a = 1.0 / self.deceleration

    # ----------------------------------------------------------------- public
    def compute(
        self,
        state: RobotState,
        u: ArrayLike,
        distances: LinkDistances,
        obstacles: Sequence[Obstacle] = (),
    ) -> SSMResult:
        """The limited command for ``u`` given the link distances at the state's configuration.

        Args:
            state: Robot state (updated at θ).
            u: Nominal command ū, shape (n,) [rad/s].
            distances: The exact link–obstacle distances at θ (e.g. ``step.field.distances``).
            obstacles: The obstacles of ``distances`` (their kind and tracked speeds set v_h
                and the constant terms, see the module docstring).
        """
        if self.method == "uniform":
            return self.compute_uniform(state, u, distances, obstacles)
        f = _formulas()
        if f is _COMPILED and _daqp.available():  # _start and the loop below in one call
            u_bar = as_vector(u, state.n, "u", ConfigurationError)
            n_l, n_o = distances.distances.shape
            if n_o == 0:
                return self._empty(u_bar, n_l)
            # the pair table (packed, unpacked when asked for) and the pass in one call
            args, fout, iout = self._table_args(state, distances, obstacles)
            m, f_l, sep_min, method, u, v_r, allowed, s_star, *rep = f["ssm_cycle"](
                *args, fout, iout, u_bar, _FRACTIONS, self._inv_a, self._vmax,
                self.deceleration, RETREAT_TOLERANCE, _daqp.FUNCTION, _SETTINGS,
            )  # fmt: skip
            packed = (fout, iout, m, f_l, sep_min, (n_l, n_o), args[6].shape[-1])
            self._last = (distances, state.q, tuple(obstacles), packed)
            return self._result(
                packed, u_bar, u, (s_star, s_star, None, 1.0)[method], allowed,
                _METHOD_NAMES[method], f, v_r, rep,
            )  # fmt: skip
        start = self._start(state, u, distances, obstacles)
        if isinstance(start, SSMResult):
            return start
        u_bar, f, pairs, tau, allowed, s_star = start
        uniform = s_star * u_bar
        d = uniform - u_bar  # ‖·‖ as np.linalg.norm: √(dᵀd)
        best, best_dist = None, math.sqrt(float(d @ d)) * (1.0 - 1e-9)
        tried = verified = False
        qp = None  # the rows of the QP, shared by the stop-time bounds
        for fraction in STOP_TIME_FRACTIONS:
            t_bound = fraction * tau
            if not t_bound > 0:
                continue
            tried = True
            if best is not None:
                # every candidate lies in its box |u_i| ≤ a_i T: no closer than ū's distance
                # to the box; skip the QP if that already loses (the margin covers the
                # round-off of both norms, so the choice is the one the QP would give)
                cap = self._cap(t_bound)
                e = u_bar - np.minimum(np.maximum(u_bar, -cap), cap)
                if math.sqrt(float(e @ e)) > best_dist * (1.0 + 1e-9):
                    continue
            if qp is None:
                qp = _least_distance_setup(u_bar, pairs.rows)
            cand = self._directional(pairs, qp, t_bound, f)
            if cand is None:
                continue
            verified = True
            d = cand[0] - u_bar
            dist = math.sqrt(float(d @ d))
            if dist < best_dist:
                best, best_dist = cand, dist
        if best is None:
            method = "fallback" if tried and not verified else "uniform"
            return self._result(pairs, u_bar, uniform, s_star, allowed, method, f)
        return self._result(pairs, u_bar, best[0], None, allowed, "directional", f, best[1])

    def compute_uniform(
        self,
        state: RobotState,
        u: ArrayLike,
        distances: LinkDistances,
        obstacles: Sequence[Obstacle] = (),
    ) -> SSMResult:
        """The uniform scaling u = s ū (module docstring): the safe fallback of :meth:`compute`.

        Args: as :meth:`compute`.
        """
        start = self._start(state, u, distances, obstacles)
        if isinstance(start, SSMResult):
            return start
        u_bar, f, pairs, _, allowed, s = start
        return self._result(pairs, u_bar, s * u_bar, s, allowed, "uniform", f)

    def _start(self, state, u, distances, obstacles) -> SSMResult | tuple:
        """The part both methods share: the ``"nominal"`` result when ū is admissible (or
        there is no obstacle), else (ū, the formulas, the pairs, τ̄, s* of every pair, the
        uniform scale s)."""
        u_bar = as_vector(u, state.n, "u", ConfigurationError)
        n_l, n_o = distances.distances.shape
        if n_o == 0:
            return self._empty(u_bar, n_l)
        f = _formulas()
        pairs = self._pairs(state, distances, obstacles)
        tau = self._tau(u_bar)
        allowed, s, v_bar = self._uniform(pairs, u_bar, tau, f)
        if s >= 1.0:
            return self._result(pairs, u_bar, u_bar.copy(), 1.0, allowed, "nominal", f, v_bar)
        return u_bar, f, pairs, tau, allowed, s

    def admits(
        self,
        state: RobotState,
        u: ArrayLike,
        distances: LinkDistances,
        obstacles: Sequence[Obstacle] = (),
        *,
        free_pairs: bool = True,
    ) -> bool:
        """True if the command ``u`` passes the monitor's verification: |u| ≤ θ̇_max and every
        pair retreats (v_r ≤ 10⁻⁹ m/s) or keeps S ≥ S_p at u's own v_r and T_s — the check
        every command of :meth:`compute` passes. ``free_pairs=False`` checks only the pairs
        within the distance cutoff (a free pair's v_r is its link's speed bound in any
        direction, so every fast motion fails it).

        Used on a command changed after the monitor (the evasion layer's, see
        :class:`~hrica.safety.SafetyLayer`). Reuses the pairs of the last :meth:`compute` on the
        same ``distances``, configuration and obstacles.
        """
        if not (type(u) is np.ndarray and u.shape == (state.n,) and u.dtype == np.float64):
            u = as_vector(u, state.n, "u")
        if distances.distances.shape[1] == 0:
            return bool((np.abs(u) <= self._vmax).all())
        pairs = self._cached_pairs(state, distances, obstacles)
        f = _formulas()
        if free_pairs:
            return self._verify(pairs, u, f) is not None
        sep, v_h, margin = pairs.within_terms
        if f is _COMPILED:
            return f["admits_within"](
                pairs.rows, u, self._vmax, sep, v_h, margin, self._inv_a,
                self.params.reaction_time, RETREAT_TOLERANCE,
            )  # fmt: skip
        if not (np.abs(u) <= self._vmax).all():
            return False
        v_r = pairs.rows @ u  # −∇ηᵀu of the pairs within the cutoff
        return f["admissible"](
            v_h, margin, v_r, self._tau(u), self.params.reaction_time, sep, RETREAT_TOLERANCE
        )

    def approach_caps(
        self,
        state: RobotState,
        distances: LinkDistances,
        obstacles: Sequence[Obstacle],
        stop_time: float,
    ) -> NDArray[np.float64]:
        """max(v_a(T) − 10⁻⁹, 0) of every pair within the cutoff at the stop-time bound
        T = ``stop_time`` [s], inf for a free pair, shape (n_l, n_o) [m/s]: a command with
        −∇ηᵀu ≤ cap for every pair and T_s ≤ T passes :meth:`admits` (``free_pairs=False``)."""
        pairs = self._cached_pairs(state, distances, obstacles)
        out = np.full(pairs.sep.size, np.inf)
        w = _formulas()["allowed_speed"](
            *pairs.within_terms, float(stop_time), self.params.reaction_time
        )
        out[pairs.within_idx] = np.maximum(w - RETREAT_TOLERANCE, 0.0)
        return out.reshape(pairs.shape)

    def _cached(self, state, distances, obstacles) -> _Pairs | tuple | None:
        """The pairs of the last :meth:`compute` if it was on the same ``distances``,
        configuration and obstacles (a tuple: packed by the compiled compute), else None."""
        last = getattr(self, "_last", None)
        if (
            last is not None
            and last[0] is distances
            and last[1] is state.q
            and len(last[2]) == len(obstacles)
            and all(a is b for a, b in zip(last[2], obstacles, strict=True))
        ):
            return last[3]
        return None

    def _cached_pairs(self, state, distances, obstacles) -> _Pairs:
        pairs = self._cached(state, distances, obstacles)
        if pairs is None:
            return self._make_pairs(state, distances, obstacles)
        if type(pairs) is tuple:
            pairs = _unpack(*pairs)
            self._last = (*self._last[:3], pairs)
        return pairs

    def within_check(self, state, distances, obstacles) -> tuple:
        """The arguments after ``u`` of the compiled check of a command on the pairs within the
        cutoff (:meth:`admits` with ``free_pairs=False``): (rows, S, v_h, margin, 1/a, θ̇_max,
        T_r, tolerance), from the last :meth:`compute` on the same inputs."""
        rows, (sep, v_h, margin) = self._within_pairs(state, distances, obstacles)
        return (rows, sep, v_h, margin, self._inv_a, self._vmax, self.params.reaction_time,
                RETREAT_TOLERANCE)  # fmt: skip

    def _within_pairs(self, state, distances, obstacles) -> tuple:
        """(rows, (S, v_h, margin)) of the pairs within the cutoff (:class:`_Pairs`)."""
        pairs = self._cached(state, distances, obstacles)
        if type(pairs) is tuple:
            fout, _, m, _, _, shape, n = pairs
            return _within_view(fout, shape[0] * shape[1], m, n)
        pairs = self._cached_pairs(state, distances, obstacles)
        return pairs.rows, pairs.within_terms

    # ---------------------------------------------------------------- private
    def _empty(self, u_bar: NDArray[np.float64], n_l: int) -> SSMResult:
        empty = np.zeros((n_l, 0))
        tau = self._tau(u_bar)
        return SSMResult(
            1.0, u_bar.copy(), np.inf, 0.0, None, empty, empty, empty, tau, "nominal", empty
        )

    def _tau(self, u: NDArray[np.float64]) -> float:
        """T_s = max_i |u_i| / a_i [s] (:func:`stop_time`)."""
        return _formulas()["stop_time"](u, self._inv_a)

    def _pairs(
        self, state: RobotState, distances: LinkDistances, obstacles: Sequence[Obstacle]
    ) -> _Pairs:
        pairs = self._make_pairs(state, distances, obstacles)
        self._last = (distances, state.q, tuple(obstacles), pairs)  # for :meth:`admits`
        return pairs

    def _terms(self, distances: LinkDistances, obstacles: Sequence[Obstacle]) -> tuple:
        """The arguments of :func:`pair_table`: the distances, η_lim, v_h and the margin of
        each obstacle (:meth:`SSMParameters.obstacle_terms`), T_r, ∇η."""
        n_o = distances.distances.shape[1]
        p = self.params
        vh_o, margin_o = np.empty(n_o), np.empty(n_o)
        for k in range(n_o):
            vh_o[k], margin_o[k] = p.obstacle_terms(obstacles[k] if k < len(obstacles) else None)
        return (
            distances.distances, distances.within, distances.eta_lim, vh_o, margin_o,
            p.reaction_time, distances.gradients,
        )  # fmt: skip

    def _table_args(self, state, distances, obstacles) -> tuple:
        """The arguments of the compiled ``pair_stack_packed`` (:meth:`_terms`, ``data.J``,
        the placements, the links' ends and support) and its two buffers."""
        geoms, ends, radii_all, support = self._link_ends(state, distances)
        n_l, n_o = distances.distances.shape
        n = distances.gradients.shape[-1]
        P = n_l * n_o
        args = (
            *self._terms(distances, obstacles), state.data.J, self._placements(state), geoms,
            ends, radii_all, support,
        )  # fmt: skip
        fout = np.empty(P * (10 + 2 * n) + 9 * n_l * n + n_l)
        return args, fout, np.empty(3 * P, dtype=np.intp)

    def _make_pairs(
        self, state: RobotState, distances: LinkDistances, obstacles: Sequence[Obstacle]
    ) -> _Pairs:
        f = _formulas()
        if f is _COMPILED:  # the table and the stack below in one compiled call
            args, fout, iout = self._table_args(state, distances, obstacles)
            m, f_l, sep_min = f["pair_stack_packed"](*args, fout, iout)
            n_l, n_o = distances.distances.shape
            return _unpack(fout, iout, m, f_l, sep_min, (n_l, n_o), args[6].shape[-1])
        n_l, n_o = distances.distances.shape
        (
            sep, v_h, margin, a0, free_bound, has_free, within_idx, rows, sep_w, vh_w, m_w,
            free_idx, a0_f, vh_f, sep_min,
        ) = f["pair_table"](*self._terms(distances, obstacles))  # fmt: skip
        n = distances.gradients.shape[-1]
        grads = distances.gradients.reshape(n_l * n_o, n)
        if not free_idx.size:
            radii, stack = np.zeros(0), grads
        else:
            jac, radii = self._link_speed_jacobians(state, distances, np.flatnonzero(has_free))
            stack = np.concatenate((grads, jac.reshape(-1, n)))
        stack = np.ascontiguousarray(stack)
        return _Pairs(
            (n_l, n_o), sep, v_h, margin, a0, within_idx, rows, free_idx, free_bound, radii,
            stack, sep_min, (sep_w, vh_w, m_w), (a0_f, vh_f),
        )  # fmt: skip

    @staticmethod
    def _speeds(pairs: _Pairs, u: NDArray[np.float64], f: dict) -> NDArray[np.float64]:
        """v_r of every pair at u, row-major (n_l n_o,) [m/s] (free pairs: the link speed
        bound, :func:`pair_speeds`)."""
        return f["pair_speeds"](pairs.stack @ u, pairs.sep.size, pairs.free_bound, pairs.radii)

    def _uniform(
        self, pairs: _Pairs, u_bar: NDArray[np.float64], tau: float, f: dict
    ) -> tuple[NDArray[np.float64], float, NDArray[np.float64]]:
        """s* of every pair, the uniform scale min(1, min s*) ≥ 0 and v̄_r (the speeds at ū)."""
        v_bar = self._speeds(pairs, u_bar, f)
        allowed = f["allowed_scales"](pairs.a0, pairs.v_h, v_bar, tau, self.params.reaction_time)
        return allowed, max(min(1.0, float(allowed.min())), 0.0), v_bar

    def _cap(self, t_bound: float) -> NDArray[np.float64]:
        """|u_i| ≤ min(θ̇_max,i, a_i T), shape (n,) [rad/s]."""
        return np.minimum(self._vmax, self.deceleration * t_bound)

    def _directional(
        self, pairs: _Pairs, qp: _LeastDistance, t_bound: float, f: dict
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """The QP command for the stop-time bound T = ``t_bound`` [s] and its v_r, verified,
        or None (``qp``: the QP's rows and ū, shared by the bounds)."""
        t_r = self.params.reaction_time
        # rows 1 nm/s (RETREAT_TOLERANCE) inside v_a, and still ≥ 0 so that u = 0 is feasible
        b, lo, cap = f["qp_bounds"](
            *pairs.within_terms, t_bound, t_r, self._vmax, self.deceleration, RETREAT_TOLERANCE
        )
        u = _least_distance_solve(qp, b, lo, cap)
        if u is None:  # cannot happen (u = 0 is feasible): the safe side anyway
            return None
        a0_f, vh_f = pairs.free_terms
        u, v_r, ok = f["verified_candidate"](
            u, lo, cap, pairs.stack, pairs.sep.size, pairs.free_bound, pairs.radii,
            pairs.free_idx, a0_f, vh_f, self._inv_a, t_r, pairs.v_h, pairs.margin, pairs.sep,
            self._vmax, RETREAT_TOLERANCE,
        )  # fmt: skip
        if not ok:
            v_r = None
        return None if v_r is None else (u, v_r)

    def _verify(
        self,
        pairs: _Pairs,
        u: NDArray[np.float64],
        f: dict,
        v_r: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64] | None:
        """v_r at u if |u| ≤ θ̇_max and every pair has S ≥ S_p at the actual u (v_r, T_s
        recomputed) or retreats; None otherwise (``v_r``: the speeds at u if known)."""
        if not (np.abs(u) <= self._vmax).all():  # also False for NaN
            return None
        if v_r is None:
            v_r = self._speeds(pairs, u, f)
        ok = f["admissible"](
            pairs.v_h, pairs.margin, v_r, self._tau(u), self.params.reaction_time, pairs.sep,
            RETREAT_TOLERANCE,
        )  # fmt: skip
        return v_r if ok else None

    def _result(
        self,
        pairs: _Pairs,
        u_bar: NDArray[np.float64],
        u: NDArray[np.float64],
        scale: float | None,
        allowed: NDArray[np.float64],
        method: str,
        f: dict,
        v_r: NDArray[np.float64] | None = None,
        rep: list | None = None,
    ) -> SSMResult:
        """The full (n_l, n_o) report of the command ``u`` (``v_r``: its speeds if known;
        ``rep``: its :func:`report` if known)."""
        if v_r is None:
            v_r = self._speeds(pairs, u, f)
        t_s, protective, j, a_s = rep or f["report"](
            u, self._inv_a, pairs.sep, pairs.v_h, pairs.margin, v_r, self.params.reaction_time
        )  # j: the first least slack
        if scale is None:
            nn = float(u_bar @ u_bar)
            scale = 1.0 if nn == 0.0 else min(max(float(u_bar @ u) / nn, 0.0), 1.0)
        if type(pairs) is tuple:  # the packed table of the compiled compute
            shape, sep_min = pairs[5], pairs[4]
        else:
            shape, sep_min = pairs.shape, pairs.sep_min
        return SSMResult(
            scale, u, sep_min, float(protective[j]), divmod(j, shape[1]),
            v_r.reshape(shape), protective.reshape(shape), allowed.reshape(shape), t_s, method,
            a_s.reshape(shape),
        )  # fmt: skip

    def _link_maps(self, distances: LinkDistances) -> tuple[NDArray, NDArray]:
        """Per link, the (9, 6) map from its joint twist to the velocities of its segment
        ends and ω, and its radius (cached): shapes (n_l, 9, 6), (n_l,).

        A body point x (joint frame) moves at v + ω × x = v − [x]× ω in the joint frame; rows
        0–2 and 3–5 are the two ends, 6–8 ω. Norms do not depend on the frame, so the map is
        constant with the joint's LOCAL Jacobian.
        """
        key = distances.links
        if getattr(self, "_maps_key", None) is not key:
            gm = self.robot.collision_model
            maps, radii = [], []
            for link in distances.links:
                go = gm.geometryObjects[link.geometry]
                seg = segment_of(go.geometry, go.placement)  # in the joint frame
                if seg is None:  # another shape: its bounding sphere about its origin
                    go.geometry.computeLocalAABB()
                    c = go.placement.translation
                    seg = (c, c, float(go.geometry.aabb_radius))
                M = np.zeros((9, 6))
                for e in range(2):
                    M[3 * e : 3 * e + 3, :3] = np.eye(3)
                    M[3 * e : 3 * e + 3, 3:] = -pin.skew(np.asarray(seg[e], dtype=np.float64))
                M[6:, 3:] = np.eye(3)
                maps.append(M)
                radii.append(float(seg[2]))
            self._maps_key = key
            self._maps = (np.array(maps), np.array(radii))
        return self._maps

    def _placements(self, state: RobotState) -> NDArray[np.float64] | None:
        """The (n_g, 12) view of the state's ``oMg``
        (:func:`~hrica.avoidance.primitive_pairs.placement_view`, kept per ``GeometryData``),
        or None."""
        data = state.collision_data
        last = getattr(self, "_view_of", None)
        if last is None or last[0] is not data:
            from ..avoidance.primitive_pairs import placement_view

            self._view_of = last = (data, placement_view(data.oMg))
        return last[1]

    def _link_ends(self, state: RobotState, distances: LinkDistances) -> tuple:
        """Per link (cached): its geometry, the segment ends in the geometry frame (n_l, 2, 3)
        (a shape that is not a capsule: its origin, with its bounding radius), the radii
        (n_l,) [m] and the support columns (n_l, n) of its joint."""
        key = distances.links
        if getattr(self, "_ends_key", None) is not key:
            from ..avoidance.link_distances import _support_masks

            gm = self.robot.collision_model
            masks = _support_masks(state.model)
            ends, radii = [], []
            for link in distances.links:
                geom = gm.geometryObjects[link.geometry].geometry
                seg = segment_of(geom, pin.SE3.Identity())
                if seg is None:
                    geom.computeLocalAABB()
                    seg = (np.zeros(3), np.zeros(3), float(geom.aabb_radius))
                ends.append((seg[0], seg[1]))
                radii.append(float(seg[2]))
            self._ends_key = key
            self._ends = (
                np.array([link.geometry for link in distances.links], dtype=np.intp),
                np.array(ends, dtype=np.float64).reshape(-1, 2, 3), np.array(radii),
                np.ascontiguousarray(masks[[link.joint for link in distances.links]]),
            )  # fmt: skip
        return self._ends

    def _link_speed_jacobians(
        self, state: RobotState, distances: LinkDistances, links: NDArray[np.intp]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Jacobians of the segment ends and of ω of ``links`` (joint frames), (f, 9, n), and
        their radii (f,) [m]."""
        maps, radii = self._link_maps(distances)
        model, data = state.model, state.data
        joints = [distances.links[i].joint for i in links]
        J = np.array([pin.getJointJacobian(model, data, j, _LOCAL) for j in joints])
        return maps[links] @ J, radii[links]
