r"""Velocity dampers: the whole arm, tool included, gets out of a person's way (issue #12).

A constraint layer over any joint command ū (the paper's eqs 7, 14, 22, or the SSM's output):

.. math::
    u = \arg\min_u \tfrac12 (u - \bar u)^\top W (u - \bar u)

subject to, for every pair with distance d < d_i,

* **velocity damper** (Faverjon & Tournassoud 1987; Kanoun et al. 2011): the rate of the
  distance keeps up with the damper,

  .. math::
      n^\top \bigl(J_p(p_L)\, u - v_O\bigr) \;\ge\; -\xi\, \frac{d - d_s}{d_i - d_s}
      \quad\Longleftrightarrow\quad
      -\nabla\eta^\top u \;\le\; \xi \frac{d - d_s}{d_i - d_s} - n^\top v_O,

  with n the unit normal from the obstacle to the link, ∇η = J_p(p_L)ᵀ n (shape (n,)
  [m/rad], :class:`~hrica.avoidance.LinkDistances`) and v_O the obstacle's velocity [m/s]
  (``Obstacle.velocity``: a cluster's tracked velocity, a known shape's declared one). Only the
  approaching part counts, nᵀv_O ← max(nᵀv_O, 0): a noisy "receding" estimate never licenses
  the arm to approach. Above d_s the link may approach at most at ξ (d − d_s)/(d_i − d_s); a
  person walking at it at ‖v_O‖ makes the bound negative: the link is **driven away** as fast
  as the person approaches, not only slowed down. Below d_s the bound is negative: the link
  must separate.
* **separation** below d_s (contact included, d ≤ 0): ∇ηᵀu ≥ v_sep > 0 (merged with the
  damper row: the tighter of both). Its bound is negative, and a relaxation (below) only
  scales it toward 0, never past it: ∇ηᵀu ≥ 0 holds for every command returned — no command
  ever reduces the distance of a pair in contact or inside d_s by the robot's own motion.

The same rows (with their own ξ, d_i, d_s, and v_O = 0) apply to

* **self-collision**: every pair of ``robot.collision_pairs`` (the SRDF-filtered pairs) of
  capsules on different joints that is at least d_s apart at q_home (the UR models' capsules
  overlap at the joints in every pose: those pairs are left out), with
  ∇η = (J_p(p_a) − J_p(p_b))ᵀ n, n from b to a;
* **fixtures**: known shapes (a table: ``Obstacle.from_shape``), measured by Coal;

and per joint,

* **joint position dampers**: u_i ≤ max(0, ξ_q (θ_max − θ_i − ρ_s)/(ρ_i − ρ_s)) near the
  upper bound and u_i ≥ −max(0, ξ_q (θ_i − θ_min − ρ_s)/(ρ_i − ρ_s)) near the lower one;
* **velocity and position limits**: ℓ ≤ u ≤ h with ℓ_i = max(−θ̇_max,i, min(0,
  (θ_min,i + m − θ_i)/Δt)), h_i likewise (exactly :func:`~hrica.control.limit_command`'s set, so
  the final limiter leaves the command unchanged).

Optionally (:meth:`EvasionLayer.compute`, ``approach_cap``) every pair within the distance
cutoff also gets −∇ηᵀu ≤ cap (the SSM's verified approach speed, see
:class:`~hrica.safety.SafetyLayer`): evasion then never makes a pair approach faster than the
monitor allowed.

A pair whose gradient is (numerically) zero, ‖∇η‖ < 10⁻⁶ m/rad, is left out: no joint can
change its distance.

**Infeasibility**: the joint dampers and the box contain u = 0, so only damper rows that
demand a retreat (b < 0) can empty the set (two people squeezing the arm, a person pushing the
tool into the table). The command is then the **least-relaxed** one (:mod:`hrica.safety.qp`):
every demanded retreat speed is scaled by the same factor 1 − λ*, λ* the smallest that makes
the set non-empty — each pair still separates in its own direction at (1 − λ*) of its demand,
and none below d_s approaches. Not a ramped stop: a stop gives up every demanded retreat
(λ = 1); not slacks with a large weight: DAQP reported such slack problems infeasible on
degenerate instances (many nearly parallel rows), which a safety layer cannot afford. If DAQP
fails even at λ = 1 (a degenerate cone of rows through u = 0), the command is u = 0 (status
``failed``), which satisfies every row at λ = 1.

Defaults (:class:`EvasionParameters`): d_i = 0.4 m, d_s = 0.08 m and ξ = 0.8 m/s for
obstacles (the issue's prototype: +10 / +17 / +20 cm at 0.5 / 1.0 / 1.6 m/s in the walk-across);
ξ d_s/(d_i − d_s) = 0.2 m/s is the retreat demanded at contact from a still person.
v_sep = 0.05 m/s. Self-collision: d_i = 0.06 m, d_s = 0.01 m, ξ = 0.3 m/s; fixtures:
d_i = 0.15 m, d_s = 0.03 m, ξ = 0.5 m/s; joints: ρ_i = 0.15 rad, ρ_s = 1° (the controller's
limit margin), ξ_q = 1 rad/s.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .. import fast
from .._validation import as_vector, positive
from ..avoidance.link_distances import LinkDistanceCalculator, LinkDistances
from ..exceptions import InvalidParameterError
from ..geometry import segment_distances
from ..geometry.closest import closest_segment_box
from ..obstacles import Obstacle
from ..robots.capsules import segment_of
from ..robots.robot import Robot
from ..state import RobotState
from . import _daqp
from ._kernels import KERNELS as _KERNELS
from ._kernels import tail_kernel as _tail_kernel
from .qp import _ACTIVE_TOL, _SETTINGS, _STATUS, QPSolution, WeightedProjection

__all__ = ["EvasionLayer", "EvasionParameters", "EvasionResult", "EvasionRows", "scene_fixtures"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
_MIN_GRADIENT2 = 1e-12  # (1e-6 m/rad)²: rows with a smaller ‖∇η‖² are left out
#: Row kinds of :class:`EvasionRows`.
KINDS = ("obstacle", "self", "fixture", "joint")


@dataclass(frozen=True)
class EvasionParameters:
    """Damper parameters (module docstring for the defaults).

    Attributes:
        xi: ξ of obstacle pairs [m/s]. influence: d_i [m]. safety: d_s [m] (< d_i).
        separation_speed: v_sep, the least separation speed below d_s [m/s] (> 0).
        self_xi, self_influence, self_safety: The same for self-collision pairs.
        fixture_xi, fixture_influence, fixture_safety: The same for fixtures.
        joint_xi: ξ_q [rad/s]. joint_influence: ρ_i [rad]. joint_safety: ρ_s [rad].
    """

    xi: float = 0.8
    influence: float = 0.4
    safety: float = 0.08
    separation_speed: float = 0.05
    self_xi: float = 0.3
    self_influence: float = 0.06
    self_safety: float = 0.01
    fixture_xi: float = 0.5
    fixture_influence: float = 0.15
    fixture_safety: float = 0.03
    joint_xi: float = 1.0
    joint_influence: float = 0.15
    joint_safety: float = math.radians(1.0)

    def __post_init__(self) -> None:
        for name in (
            "xi", "separation_speed", "self_xi", "fixture_xi", "joint_xi",
            "influence", "self_influence", "fixture_influence", "joint_influence",
        ):  # fmt: skip
            positive(getattr(self, name), name)
        for s, i in (
            ("safety", "influence"),
            ("self_safety", "self_influence"),
            ("fixture_safety", "fixture_influence"),
            ("joint_safety", "joint_influence"),
        ):
            positive(getattr(self, s), s, allow_zero=True)
            if not getattr(self, s) < getattr(self, i):
                raise InvalidParameterError(
                    f"{s} must be < {i}, got {getattr(self, s)!r} >= {getattr(self, i)!r}"
                )

    def damper_bound(self, d, kind: str):
        """ξ (d − d_s)/(d_i − d_s) of a pair at distance d [m] [m/s] (kind: obstacle, self,
        fixture; d a float or an array of distances)."""
        if kind == "obstacle":
            xi, di, ds = self.xi, self.influence, self.safety
        elif kind == "self":
            xi, di, ds = self.self_xi, self.self_influence, self.self_safety
        else:
            xi, di, ds = self.fixture_xi, self.fixture_influence, self.fixture_safety
        return xi * (d - ds) / (di - ds)


class EvasionRows(NamedTuple):
    """The constraint rows of one cycle, −∇ηᵀu ≤ b for pairs and ±u_i ≤ b for joints.

    Attributes:
        kind: Per row, one of ``obstacle``, ``self``, ``fixture`` (a damper or a cap) or
            ``joint``.
        label: Per row, ``"link|obstacle"``, ``"a|b"`` or the joint name.
        distance: Per row, d [m] (a joint row: the distance to its bound [rad]).
        A: Rows, shape (m, n). b: Bounds, shape (m,).
        soft: May be relaxed, shape (m,).
        pair: Per row, the (link, obstacle) index into the obstacle ``LinkDistances`` or
            (−1, −1).
        witness: Per row, the witness point on the link and on the other body (obstacle,
            fixture or the other capsule), shape (m, 2, 3) [m] (NaN for a joint row).
    """

    kind: tuple[str, ...]
    label: tuple[str, ...]
    distance: NDArray[np.float64]
    A: NDArray[np.float64]
    b: NDArray[np.float64]
    soft: NDArray[np.bool_]
    pair: tuple[tuple[int, int], ...]
    witness: NDArray[np.float64] | None = None


class EvasionResult(NamedTuple):
    """One :meth:`EvasionLayer.compute`.

    Attributes:
        u: The command, shape (n,) [rad/s] (finite, within the velocity and position limits).
        nominal: ū, shape (n,) [rad/s].
        rows: The constraints of the cycle.
        solution: The QP's result (status ``optimal``, ``relaxed`` or ``failed``).
        rate: Value of each row at u, −∇ηᵀu (the robot-induced approach speed [m/s]) or ±u_i,
            shape (m,).
        distances: The obstacle distances used (None without obstacles).
    """

    u: NDArray[np.float64]
    nominal: NDArray[np.float64]
    rows: EvasionRows
    solution: QPSolution
    rate: NDArray[np.float64]
    distances: LinkDistances | None
    #: The SSM's verification of u (:class:`~hrica.safety.SafetyLayer`): ``"unchecked"`` (no
    #: SSM, or stopping), ``"admissible"`` (u passed it), ``"stop-time capped"`` (u failed it
    #: and was solved again within |u_i| ≤ a_i T_s of the SSM's command, and passed) or
    #: ``"ssm command"`` (that failed too: u is the SSM's command).
    ssm_check: str = "unchecked"

    @property
    def constraints(self) -> int:
        """Number of rows (pairs and joints) besides the box."""
        return len(self.rows.b)

    @property
    def active(self) -> NDArray[np.bool_]:
        """Rows at their bound, shape (m,)."""
        return self.solution.active

    @property
    def deviation(self) -> float:
        """‖u − ū‖ [rad/s]: how far the task yielded."""
        d = self.u - self.nominal
        return math.sqrt(float(d @ d))


def scene_fixtures(primitives: Sequence[object]) -> list[Obstacle]:
    """The boxes of a scene's environment (:func:`~hrica.scene.paper_environment`: the table
    and the box on it) as fixtures (known shapes, ``human=False``); planes (floor, wall) are
    left out (the arm's base stands on the floor)."""
    import coal

    from ..scene.primitives import Box

    out = []
    for prim in primitives:
        if isinstance(prim, Box):
            shape = coal.Box(*(2.0 * np.asarray(prim.half_extents, dtype=np.float64)))
            obs = Obstacle.from_shape(shape, prim.placement, label=prim.name, human=False)
            h = np.asarray(prim.half_extents, dtype=np.float64)
            obs.bounds = np.array([-h, h])  # lets the distance calculator skip far links
            out.append(obs)
    return out


def _world_box(obs: Obstacle) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Corners (lo, hi) of a base-frame box containing a fixture with ``bounds``, or None."""
    if obs.bounds is None:
        return None
    c = 0.5 * (obs.bounds[0] + obs.bounds[1])
    e = 0.5 * (obs.bounds[1] - obs.bounds[0])
    c, e = obs.placement.act(c), np.abs(obs.placement.rotation) @ e
    return c - e, c + e


class _SelfPairs:
    """The self-collision capsule pairs of a robot: different joints, both capsules, and
    apart by at least d_s at q_home (a pair that overlaps in the robot's own rest pose is a
    modelling overlap, e.g. the UR capsules at the joints, not a collision to avoid)."""

    def __init__(self, robot: Robot, safety: float) -> None:
        gm = robot.collision_model
        state = RobotState(robot, robot.q_home)
        oMg = state.collision_data.oMg
        pairs = []
        for i, j in robot.collision_pairs:
            gi, gj = gm.geometryObjects[i], gm.geometryObjects[j]
            if int(gi.parentJoint) == int(gj.parentJoint):
                continue  # rigidly attached: the distance cannot change
            if segment_of(gi.geometry, gi.placement) is None:
                continue
            if segment_of(gj.geometry, gj.placement) is None:
                continue
            a1, b1, r1 = segment_of(gi.geometry, oMg[i])
            a2, b2, r2 = segment_of(gj.geometry, oMg[j])
            if float(segment_distances(a1, b1, a2, b2).distance) - r1 - r2 < safety:
                continue
            pairs.append((i, j))
        self.pairs = pairs
        self.i = np.array([p[0] for p in pairs], dtype=np.intp)
        self.j = np.array([p[1] for p in pairs], dtype=np.intp)
        self.joints = [
            (int(gm.geometryObjects[i].parentJoint), int(gm.geometryObjects[j].parentJoint))
            for i, j in pairs
        ]
        self.names = [
            f"{gm.geometryObjects[i].name}|{gm.geometryObjects[j].name}" for i, j in pairs
        ]
        self.geoms = sorted({g for pair in pairs for g in pair})
        slot = {g: k for k, g in enumerate(self.geoms)}
        self.si = np.array([slot[i] for i, _ in pairs], dtype=np.intp)
        self.sj = np.array([slot[j] for _, j in pairs], dtype=np.intp)
        half, radius = [], []
        for g in self.geoms:
            a, b, r = segment_of(gm.geometryObjects[g].geometry, pin.SE3.Identity())
            half.append(0.5 * float(np.linalg.norm(b - a)))
            radius.append(r)
        self.half = np.array(half)
        self.radius = np.array(radius)
        self.reach = (self.half + self.radius)[self.si] + (self.half + self.radius)[self.sj]


def damper_rows(
    D, within, normals, gradients, v_o, cap, mode: int, di, ds, xi, v_sep, p_link, p_obstacle
):
    r"""The pair rows −∇ηᵀu ≤ b of one distance set, vectorised over the pairs (row-major).

    Which pairs: ``mode`` 0 those within d_i, 1 every pair within the cutoff (each capped by
    ``cap``, (n_l, n_o) [m/s]), 2 (stopping) those below d_s, with b = 0 ("never closer").
    Otherwise b = min(cap, ξ (d − d_s)/(d_i − d_s) − max(nᵀv_O, 0)) within d_i and
    min(b, −v_sep) below d_s. ``D``, ``within`` (n_l, n_o); ``normals`` (n_l, n_o, 3);
    ``gradients`` (n_l, n_o, n); ``v_o`` (n_o, 3); ``p_link``, ``p_obstacle`` the witness points
    (n_l, n_o, 3). Returns the link and obstacle index, d [m], A = −∇ηᵀ (r, n), b (r,) and the
    witness points (r, 2, 3) [m] of the r rows (:mod:`hrica.safety._kernels` compiles it).
    """
    if mode == 2:
        use = within & (D < ds)
    elif mode == 1:
        use = within.copy()
    else:
        use = within & (D < di)
    ii, kk = np.nonzero(use)
    d = D[ii, kk]
    A = -gradients[ii, kk]
    witness = np.stack((p_link[ii, kk], p_obstacle[ii, kk]), axis=1)
    if mode == 2:
        return ii, kk, d, A, np.zeros(ii.size), witness
    b = cap[ii, kk].astype(np.float64) if mode == 1 else np.full(ii.size, np.inf)
    near = d < di
    # only the approaching part of the obstacle's velocity: max(nᵀv_O, 0)
    approach = np.maximum((normals[ii, kk] * v_o[kk]).sum(axis=1), 0.0)
    b = np.where(near, np.minimum(b, xi * (d - ds) / (di - ds) - approach), b)
    b = np.where(d < ds, np.minimum(b, -v_sep), b)
    return ii, kk, d, A, b, witness


#: Margin over the fixtures' cutoff d_i of :func:`fixtures_clear` [m]: far above the 10⁻⁹ m
#: agreement of the closed form with Coal.
_CLEAR_MARGIN = 1e-6


def _fixture_boxes(fixtures, out=None) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """Poses (n_f, 3, 4) and half extents (n_f, 3) [m] of fixtures that are all ``coal.Box``
    (read every cycle: a fixture may be moved or resized in place), or None; written into
    ``out`` (a pair of such arrays) when given."""
    n_f = len(fixtures)
    poses, halves = out if out is not None else (np.empty((n_f, 3, 4)), np.empty((n_f, 3)))
    for k, f in enumerate(fixtures):
        if type(f.geometry) is not coal.Box:
            return None
        poses[k] = f.placement.homogeneous[:3]
        halves[k] = f.geometry.halfSide
    return poses, halves


def _drop_flat(block: tuple | None) -> tuple | None:
    """``block`` without the pair rows whose distance no joint can change: ‖∇η‖ < 10⁻⁶ m/rad
    (a witness on the axis of the only joint that moves it; no command helps, and such rows
    make the QP degenerate), or None if none is left."""
    if block is None:
        return None
    A = block[3]
    keep = (A * A).sum(axis=1) >= _MIN_GRADIENT2
    if keep.all():
        return block
    if not keep.any():
        return None
    idx = np.flatnonzero(keep).tolist()
    kind, label, d, _, b, soft, pair, witness = block
    return (
        tuple(kind[i] for i in idx), [label[i] for i in idx], d[keep], A[keep], b[keep],
        soft[keep], tuple(pair[i] for i in idx), witness[keep],
    )  # fmt: skip


def _block(out: list) -> tuple | None:
    """A block of rows (:meth:`EvasionLayer.rows`) from per-row tuples (kind, label, d, −∇ηᵀ,
    b, soft, pair, witness points), or None."""
    if not out:
        return None
    kind, label, d, A, b, soft, pair, witness = zip(*out, strict=True)
    return (
        kind, list(label), np.array(d, dtype=np.float64), np.array(A, dtype=np.float64),
        np.array(b, dtype=np.float64), np.array(soft, dtype=bool), pair,
        np.array(witness, dtype=np.float64),
    )  # fmt: skip


def self_pairs_near(P, gi, gj, reach, limit: float) -> bool:
    """Some self pair may be within ``limit`` [m]: ‖c_i − c_j‖ − (h_i + r_i + h_j + r_j) <
    limit for a pair (the centre-distance bound of :meth:`EvasionLayer._self_rows`).

    ``P``: the placements of the collision objects, (n_g, 12) (R column-major, then t:
    :func:`~hrica.avoidance.primitive_pairs.placement_view`); ``gi``, ``gj``: the objects of
    each pair; ``reach``: h_i + r_i + h_j + r_j of each pair [m] (:mod:`hrica.safety._kernels`
    compiles it).
    """
    c = P[:, 9:12]
    gap = np.sqrt(((c[gi] - c[gj]) ** 2).sum(axis=1)) - reach
    return bool((gap < limit).any())


def fixtures_clear(P, geoms, half, radius, boxes, box_half, limit: float) -> bool:
    r"""Every movable capsule is at least ``limit`` [m] from every box fixture (exactly: the
    closest points of its axis a–b = c ∓ h z and the box,
    :func:`~hrica.geometry.closest.closest_segment_box`, δ − r ≥ limit), so the fixtures'
    distance calculator would find no pair within its cutoff (the caller adds a margin over
    the closed form's 10⁻⁹ m agreement with Coal).

    ``P``: placements (n_g, 12) as in :func:`self_pairs_near`; ``geoms``, ``half``,
    ``radius``: the capsules' objects, half lengths h and radii r [m]; ``boxes``: the boxes'
    poses, (n_f, 3, 4); ``box_half``: their half extents, (n_f, 3) [m]
    (:mod:`hrica.safety._kernels` compiles it).
    """
    a = np.empty(3)
    b = np.empty(3)
    for k in range(geoms.shape[0]):
        g = geoms[k]
        for j in range(3):
            z = half[k] * P[g, 6 + j]
            a[j] = P[g, 9 + j] - z
            b[j] = P[g, 9 + j] + z
        for f in range(boxes.shape[0]):
            x0, x1, x2, y0, y1, y2 = closest_segment_box(a, b, boxes[f], box_half[f])
            delta = math.sqrt((x0 - y0) ** 2 + (x1 - y1) ** 2 + (x2 - y2) ** 2)
            if delta - radius[k] < limit:
                return False
    return True


class EvasionLayer:
    """Project a joint command onto the velocity dampers (see the module docstring).

    Usable alone over :class:`~hrica.controller.AvoidanceController` for any robot::

        layer = EvasionLayer(robot, fixtures=[table])
        step = controller.step(state, reference.sample(t), obstacles)
        u = layer.compute(state, step.u, obstacles, step.field.distances).u

    Args:
        robot: The robot.
        params: The damper parameters (default :class:`EvasionParameters`).
        fixtures: Known shapes that the arm must not be driven into (the table).
        weights: w, the diagonal of W, shape (n,) (default ones: the Euclidean joint-space
            distance, as the SSM's QP).
        dt: Control period [s] (the position limits of the box).
        limit_margin: m, distance kept from the joint position limits [rad] (the controller's).
        self_collision: Include the self-collision pairs.
    """

    def __init__(
        self,
        robot: Robot,
        params: EvasionParameters | None = None,
        *,
        fixtures: Sequence[Obstacle] = (),
        weights: ArrayLike | None = None,
        dt: float = 1.0 / 500.0,
        limit_margin: float = math.radians(1.0),
        self_collision: bool = True,
    ) -> None:
        self.robot = robot
        self.params = params or EvasionParameters()
        n = robot.nv
        self.weights = (
            np.ones(n)
            if weights is None
            else as_vector(weights, n, "weights", InvalidParameterError)
        )
        if np.any(self.weights <= 0):
            raise InvalidParameterError(f"weights must be > 0, got {self.weights.tolist()}")
        self._qp = WeightedProjection(self.weights)
        self.dt = positive(dt, "dt")
        self.limit_margin = positive(limit_margin, "limit_margin", allow_zero=True)
        for k, f in enumerate(fixtures):
            if not isinstance(f, Obstacle):
                raise InvalidParameterError(
                    f"fixtures[{k}] must be a hrica.obstacles.Obstacle, got {type(f).__name__}"
                )
        self.fixtures = list(fixtures)
        p = self.params
        self._obstacle_calc = LinkDistanceCalculator(robot, p.influence)
        self._fixture_calc = LinkDistanceCalculator(robot, p.fixture_influence)
        # world boxes (lo, hi) of the fixtures for a cheap "nothing within d_i" test
        self._fixture_boxes = [_world_box(f) for f in self.fixtures]
        # the movable capsules: geometry index, half length, radius (the fixture test)
        gm = robot.collision_model
        caps = []
        for li in self._fixture_calc.links:
            seg = segment_of(gm.geometryObjects[li.geometry].geometry, pin.SE3.Identity())
            if seg is not None:
                caps.append((li.geometry, 0.5 * float(np.linalg.norm(seg[1] - seg[0])), seg[2]))
        self._moving_caps = caps
        self._all_capsules = len(caps) == len(self._fixture_calc.links)
        self._cap_half = np.array([c[1] for c in caps], dtype=np.float64)
        self._cap_radius = np.array([c[2] for c in caps], dtype=np.float64)
        boxes = [b for b in self._fixture_boxes if b is not None]
        self._box_lo = np.array([b[0] for b in boxes], dtype=np.float64).reshape(-1, 3)
        self._box_hi = np.array([b[1] for b in boxes], dtype=np.float64).reshape(-1, 3)
        self._self = _SelfPairs(robot, p.self_safety) if self_collision else None
        # the geometries whose placements a cycle reads (self pairs, movable capsules), once
        self_geoms = self._self.geoms if self._self is not None else []
        self._geoms = sorted({*self_geoms, *(c[0] for c in caps)})
        slot = {g: k for k, g in enumerate(self._geoms)}
        self._self_slots = np.array([slot[g] for g in self_geoms], dtype=np.intp)
        self._cap_slots = np.array([slot[c[0]] for c in caps], dtype=np.intp)
        self._lo = np.asarray(robot.lower, dtype=np.float64)
        self._hi = np.asarray(robot.upper, dtype=np.float64)
        self._vmax = np.asarray(robot.velocity_limit, dtype=np.float64)
        self._names = robot.joint_names
        self._joint_labels = [(f"{name}+", f"{name}-") for name in robot.joint_names]
        self._cap_geoms = np.array([c[0] for c in caps], dtype=np.intp)
        self._view_of = None  # (GeometryData, its placement view) of the last state
        n_f = len(self.fixtures)
        self._box_buffers = (np.empty((n_f, 3, 4)), np.empty((n_f, 3)))  # _fixture_boxes
        # the tail kernel's constants (_tail): limits, parameters, empty distance sets / rows
        self._limits = np.stack((self._lo, self._hi, self._vmax, self.weights))
        self._par = np.array([
            p.influence, p.safety, p.xi, p.separation_speed, p.fixture_influence,
            p.fixture_safety, p.fixture_xi, p.joint_influence, p.joint_safety, p.joint_xi,
            self.limit_margin, self.dt, _MIN_GRADIENT2, _ACTIVE_TOL,
            p.fixture_influence + _CLEAR_MARGIN, p.self_influence,
        ])  # fmt: skip
        e3 = np.zeros((0, 0, 3))
        self._no_pairs = (np.zeros((0, 0)), np.zeros((0, 0), bool), e3, np.zeros((0, 0, n)), e3, e3)
        self._no_rows = (np.zeros((0, n)), np.zeros(0), np.zeros(0), np.zeros((0, 2, 3)),
                         np.zeros(0, bool))  # fmt: skip
        self._no_admit = (np.zeros((0, n)), *(np.zeros(0),) * 3, np.ones(n), np.ones(n), 0.0, 0.0)
        self._names_of = None  # (links, labels, their "link|obstacle" names)
        self._no_vo, self._no_speed_cap = np.zeros((0, 3)), np.zeros(0)
        self._caps = (self._cap_geoms, self._cap_half, self._cap_radius)
        sp = self._self
        self._self_arrays = (sp.i, sp.j, sp.reach) if sp is not None and sp.pairs else (
            np.zeros(0, np.intp), np.zeros(0, np.intp), np.zeros(0))  # fmt: skip

    # ----------------------------------------------------------------- rows
    # Each builder returns a block of rows (kinds, labels, d, A, b, soft, pairs) or None, in
    # the order of the pairs (row-major over links × obstacles), vectorised over the pairs.
    def _pair_rows(self, dist, obstacles, kind, cap=None, stopping=False):
        p = self.params
        if kind == "obstacle":
            xi, di, ds = p.xi, p.influence, p.safety
        else:
            xi, di, ds = p.fixture_xi, p.fixture_influence, p.fixture_safety
        v_o = np.zeros((dist.distances.shape[1], 3))
        if not stopping:
            for k in range(min(len(obstacles), len(v_o))):
                v_o[k] = obstacles[k].velocity
        mode = 2 if stopping else (1 if cap is not None else 0)
        args = (
            dist.distances, dist.within, dist.normals, dist.gradients, v_o,
            cap if cap is not None else dist.distances, mode, di, ds, xi, p.separation_speed,
            dist.points_link, dist.points_obstacle,
        )  # fmt: skip
        ii, kk, d, A, b, witness = damper_rows(*args)
        r = ii.size
        if not r:
            return None
        soft = np.full(r, not stopping)
        links, labels = dist.links, dist.labels
        il, kl = ii.tolist(), kk.tolist()
        names = [f"{links[i].name}|{labels[k]}" for i, k in zip(il, kl, strict=True)]
        return _drop_flat(
            ((kind,) * r, names, d, A, b, soft, tuple(zip(il, kl, strict=True)), witness)
        )

    def _self_rows(self, state: RobotState, H, stopping: bool = False):
        sp = self._self
        if sp is None or not sp.pairs:
            return None
        p = self.params
        # capsule axes of the geometries in the pairs: centre c, half axis h z, radius r
        H = H[self._self_slots]
        c = H[:, :3, 3]
        z = H[:, :3, 2] * sp.half[:, None]
        i, j = sp.si, sp.sj
        # ‖c_i − c_j‖ − h_i − h_j − r_i − r_j ≤ d: only pairs whose bound is within d_i
        gap = np.sqrt(((c[i] - c[j]) ** 2).sum(axis=1)) - sp.reach
        near = np.flatnonzero(gap < p.self_influence)
        if not near.size:
            return None
        i, j = i[near], j[near]
        a1, b1, a2, b2 = c[i] - z[i], c[i] + z[i], c[j] - z[j], c[j] + z[j]
        r1, r2 = sp.radius[i], sp.radius[j]
        sd = segment_distances(a1, b1, a2, b2)
        d = sd.distance - r1 - r2
        out = []
        for kk in np.flatnonzero(d < p.self_influence):  # the few pairs in range
            k = int(near[kk])
            axis = sd.c1[kk] - sd.c2[kk]
            norm = float(np.linalg.norm(axis))
            if norm < 1e-9:  # crossing axes: separate along the line between the centres
                axis = c[i[kk]] - c[j[kk]]
                norm = float(np.linalg.norm(axis))
                if norm < 1e-9:
                    continue
            n_ab = axis / norm
            ja, jb = sp.joints[k]
            pa = sd.c1[kk] - r1[kk] * n_ab
            pb = sd.c2[kk] + r2[kk] * n_ab
            g = n_ab @ (self._point_jacobian(state, ja, pa) - self._point_jacobian(state, jb, pb))
            dk = float(d[kk])
            if stopping:
                if dk < p.self_safety:
                    out.append(("self", sp.names[k], dk, -g, 0.0, False, (-1, -1), (pa, pb)))
                continue
            bound = p.damper_bound(dk, "self")
            if dk < p.self_safety:
                bound = min(bound, -p.separation_speed)
            out.append(("self", sp.names[k], dk, -g, bound, True, (-1, -1), (pa, pb)))
        return _block(out)

    def _fixtures_near(self, H) -> bool:
        """False if every movable capsule's box is ≥ d_i (fixtures) from every fixture's box
        (a lower bound of the distance: Coal would find nothing in range)."""
        if not self._all_capsules or any(b is None for b in self._fixture_boxes):
            return True
        if not self._moving_caps:
            return False
        H = H[self._cap_slots]
        # world box of each capsule: centre ± (h |R e_z| + r) per axis
        e = self._cap_half[:, None] * np.abs(H[:, :3, 2]) + self._cap_radius[:, None]
        t = H[:, :3, 3]
        lo, hi = t - e, t + e
        gap = np.maximum(np.maximum(self._box_lo[:, None] - hi, lo - self._box_hi[:, None]), 0.0)
        return bool(((gap * gap).sum(axis=2) < self.params.fixture_influence**2).any())

    def _placements(self, state: RobotState) -> NDArray[np.float64]:
        """The (n_g, 12) view of the state's ``oMg``
        (:func:`~hrica.avoidance.primitive_pairs.placement_view`, kept per ``GeometryData``)."""
        data = state.collision_data
        last = self._view_of
        if last is None or last[0] is not data:
            from ..avoidance.primitive_pairs import placement_view

            self._view_of = last = (data, placement_view(data.oMg))
        return last[1]

    @staticmethod
    def _point_jacobian(state: RobotState, joint: int, point) -> NDArray[np.float64]:
        if joint == 0:
            return np.zeros((3, state.n))
        return state.point_jacobian(joint, point)

    def _joint_rows(self, q: NDArray[np.float64]):
        p = self.params
        span = p.joint_influence - p.joint_safety
        up, down = self._hi - q, q - self._lo
        room = np.stack((up, down), axis=1)  # (n, 2): to the upper, lower bound
        ji, side = np.nonzero(room < p.joint_influence)  # joint by joint, + before −
        r = ji.size
        if not r:
            return None
        x = room[ji, side]
        A = np.zeros((r, q.size))
        A[np.arange(r), ji] = np.where(side == 0, 1.0, -1.0)
        b = np.maximum(0.0, p.joint_xi * (x - p.joint_safety) / span)
        names = [self._joint_labels[i][s] for i, s in zip(ji.tolist(), side.tolist(), strict=True)]
        soft, none = np.zeros(r, dtype=bool), np.full((r, 2, 3), np.nan)
        return ("joint",) * r, names, x, A, b, soft, ((-1, -1),) * r, none

    def box(self, q: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """ℓ, h of the module docstring at θ = q, shape (n,) each [rad/s] (ℓ ≤ 0 ≤ h):
        ℓ = max(−θ̇_max, min(0, (θ_min + m − θ)/Δt)), h = min(θ̇_max, max(0, (θ_max − m − θ)/Δt))."""
        m, dt = self.limit_margin, self.dt
        lo = np.maximum(-self._vmax, np.minimum(0.0, (self._lo + m - q) / dt))
        return lo, np.minimum(self._vmax, np.maximum(0.0, (self._hi - m - q) / dt))

    def rows(
        self,
        state: RobotState,
        obstacles: Sequence[Obstacle] = (),
        distances: LinkDistances | None = None,
        approach_cap: NDArray[np.float64] | None = None,
        stopping: bool = False,
    ) -> tuple[EvasionRows, LinkDistances | None]:
        """The constraint rows at the state's configuration (see :meth:`compute`)."""
        blocks: list = []
        if obstacles and distances is None:
            distances = self._obstacle_calc.compute(state, obstacles)
        if distances is not None and distances.distances.size:
            blocks.append(self._pair_rows(distances, obstacles, "obstacle", approach_cap, stopping))
        oMg = state.collision_data.oMg
        H = np.array([oMg[g].homogeneous for g in self._geoms]) if self._geoms else None
        if self.fixtures and self._fixtures_near(H):
            fd = self._fixture_calc.compute(state, self.fixtures)
            blocks.append(self._pair_rows(fd, self.fixtures, "fixture", None, stopping))
        blocks.append(_drop_flat(self._self_rows(state, H, stopping)))
        if not stopping:
            blocks.append(self._joint_rows(state.q))
        blocks = [blk for blk in blocks if blk is not None]
        n = state.n
        if not blocks:
            e = np.zeros(0)
            rows = EvasionRows(
                (), (), e, np.zeros((0, n)), e, np.zeros(0, bool), (), np.zeros((0, 2, 3))
            )
            return rows, distances
        if len(blocks) == 1:
            kind, label, dist, A, b, soft, pair, witness = blocks[0]
        else:
            kind = sum((blk[0] for blk in blocks), ())
            label = [x for blk in blocks for x in blk[1]]
            pair = sum((blk[6] for blk in blocks), ())
            dist, A, b, soft, witness = (
                np.concatenate([blk[j] for blk in blocks]) for j in (2, 3, 4, 5, 7)
            )
        rows = EvasionRows(kind, tuple(label), dist, A, b, soft, pair, witness)
        return rows, distances

    # ----------------------------------------------------------------- public
    def compute(
        self,
        state: RobotState,
        u: ArrayLike,
        obstacles: Sequence[Obstacle] = (),
        distances: LinkDistances | None = None,
        *,
        approach_cap: ArrayLike | None = None,
        speed_cap: ArrayLike | None = None,
        stopping: bool = False,
    ) -> EvasionResult:
        """The command closest to ``u`` (in W) that satisfies every damper.

        Args:
            state: Robot state (updated at θ).
            u: ū, shape (n,) [rad/s].
            obstacles: The obstacles (their ``velocity`` is v_O).
            distances: Their link distances at θ (e.g. ``step.field.distances``, any η_lim ≥
                d_i); measured here when None.
            approach_cap: Per pair of ``distances``, shape (n_l, n_o) [m/s], a cap on
                −∇ηᵀu for every pair within the cutoff (None: dampers only).
            speed_cap: c, shape (n,) [rad/s], ≥ 0: the box also gets |u_i| ≤ c_i (the SSM's
                stop-time bound a_i T_s, see :class:`~hrica.safety.SafetyLayer`; None: the
                velocity and position limits only).
            stopping: The arm is being stopped (a watchdog stop: ``u`` is the stop ramp's
                command): only the "never closer" rows ∇ηᵀu ≥ 0 of the pairs below d_s
                (hard), no damper demands, no joint dampers — the ramp may slow a link that
                touches a person, never move it further in.

        Raises:
            InvalidParameterError: a state of another robot, bad shapes or non-finite input.
        """
        if state.robot is not self.robot and state.robot.name != self.robot.name:
            raise InvalidParameterError(
                f"state is of robot {state.robot.name!r}, evasion layer of {self.robot.name!r}"
            )
        u_bar = as_vector(u, state.n, "u", InvalidParameterError)
        cap = None
        if approach_cap is not None:
            if distances is None:
                raise InvalidParameterError("approach_cap needs the distances it refers to")
            cap = np.asarray(approach_cap, dtype=np.float64)
            if cap.shape != distances.distances.shape or (
                math.isnan(float(cap.sum())) and np.isnan(cap).any()  # sum: NaN if one is
            ):
                raise InvalidParameterError(
                    f"approach_cap must have shape {distances.distances.shape} without NaN, "
                    f"got {cap.shape}"
                )
        c = None
        if speed_cap is not None:
            c = as_vector(speed_cap, state.n, "speed_cap", InvalidParameterError)
            if np.any(c < 0):
                raise InvalidParameterError(f"speed_cap must be >= 0, got {c.tolist()}")
        if fast.enabled() and _KERNELS and _daqp.available():
            return self._tail(state, u_bar, obstacles, distances, cap, False, c, stopping)[0]
        return self._composed(state, u_bar, obstacles, distances, cap, c, stopping)

    def _composed(self, state, u_bar, obstacles, distances, cap, speed_cap, stopping):
        """:meth:`compute` after its checks, the definition: :meth:`rows`, :meth:`box` (cut
        to the speed cap), the QP, the rates."""
        rows, distances = self.rows(state, obstacles, distances, cap, stopping)
        lo, hi = self.box(state.q)
        if speed_cap is not None:
            lo, hi = np.maximum(lo, -speed_cap), np.minimum(hi, speed_cap)
        sol = self._qp.solve(u_bar, rows.A, rows.b, lo, hi, rows.soft)
        rate = rows.A @ sol.u if len(rows.b) else np.zeros(0)
        return EvasionResult(sol.u, u_bar, rows, sol, rate, distances)

    def _tail(self, state, u_bar, obstacles, distances, cap, clip_cap, speed_cap, stopping,
              admit=None):  # fmt: skip
        """:meth:`compute` after its checks, compiled (:func:`~hrica.safety._kernels.
        tail_kernel`: the rows of :meth:`rows`, the box, the QP, the rates and, with ``admit``
        (the SSM's within-pair terms), :meth:`SpeedSeparationMonitor.admits` of the command,
        in one call; Coal's fixture distances and the self rows, when a pair may be in range,
        from Python). ``clip_cap``: ``cap`` is the SSM's v_r, the cap max(v_r, 0). Returns
        (the result, admissible)."""
        if obstacles and distances is None:
            distances = self._obstacle_calc.compute(state, obstacles)
        n = state.n
        obs, v_o, mode, r_max = self._no_pairs, self._no_vo, 0, 2 * n
        if distances is not None and distances.distances.size:
            dist = distances
            obs = (dist.distances, dist.within, dist.normals, dist.gradients, dist.points_link,
                   dist.points_obstacle)  # fmt: skip
            n_l, n_o = dist.distances.shape
            v_o = np.zeros((n_o, 3))
            if not stopping:
                for k in range(min(len(obstacles), n_o)):
                    v_o[k] = obstacles[k].velocity
            mode = 2 if stopping else (1 if cap is not None else 0)
            r_max += n_l * n_o
        view = self._placements(state)
        fix, v_f, boxes, test_fix = self._no_pairs, self._no_vo, self._box_buffers, False
        fixtures = self.fixtures
        if fixtures:
            if _fixture_boxes(fixtures, self._box_buffers) is None or not self._all_capsules:
                # not all boxes, or a link that is not a capsule: the definition
                if clip_cap:
                    cap = np.where(distances.within, np.maximum(cap, 0.0), np.inf)
                return self._composed(
                    state, u_bar, obstacles, distances, cap, speed_cap, stopping
                ), None
            test_fix = bool(self._moving_caps)
        sp = self._self
        test_self = sp is not None and bool(sp.pairs)
        extra, self_block = self._no_rows, None
        flags = (mode, bool(clip_cap), bool(stopping), test_fix, test_self, admit is not None)
        args = [
            obs, v_o, cap if mode == 1 else obs[0], fix, v_f, extra, state.q, self._limits,
            self._par, flags,
            self._no_speed_cap if speed_cap is None else speed_cap, self._qp._H, u_bar,
            _daqp.FUNCTION, _SETTINGS, view, self._caps, boxes, self._self_arrays,
            self._no_admit if admit is None else admit,
        ]  # fmt: skip
        kernel = _tail_kernel()
        while True:
            r_max_all = r_max + len(fixtures) * len(self._fixture_calc.links) + len(extra[1])
            fout = np.empty(n + r_max_all * (n + 11))
            iout = np.empty(2 * r_max_all, dtype=np.intp)
            bout = np.empty(2 * r_max_all, dtype=bool)
            r_o, r_f, r_x, r_j, status, it, lam, ok = kernel(*args, fout, iout, bout)
            if r_o == -1:  # a fixture may be within d_i: Coal measures them
                fd = self._fixture_calc.compute(state, fixtures)
                args[3] = tuple(  # C-contiguous: one specialisation of the kernel
                    np.ascontiguousarray(a)
                    for a in (fd.distances, fd.within, fd.normals, fd.gradients, fd.points_link,
                              fd.points_obstacle)
                )  # fmt: skip
                args[4] = np.zeros((len(fixtures), 3))
                if not stopping:
                    for k, f in enumerate(fixtures):
                        args[4][k] = f.velocity
                flags = args[9]
                args[9] = (*flags[:3], False, *flags[4:])
            elif r_o == -2:  # a self pair may be within d_i
                oMg = state.collision_data.oMg
                H = np.array([oMg[g].homogeneous for g in self._geoms])
                self_block = _drop_flat(self._self_rows(state, H, stopping))
                if self_block is not None:
                    extra = (self_block[3], self_block[4], self_block[2], self_block[7],
                             self_block[5])  # fmt: skip
                    args[5] = extra
                flags = args[9]
                args[9] = (*flags[:4], False, flags[5])
            else:
                break
        r, m = r_o + r_f + r_x + r_j, r_max_all  # the kernel's layout of the buffers
        x, d = fout[:n], fout[n : n + r]
        o = n + m
        A = fout[o : o + r * n].reshape(r, n)
        o += m * n
        b, witness = fout[o : o + r], fout[o + m : o + m + 6 * r].reshape(r, 2, 3)
        o += 7 * m
        slack, bound, rate = (
            fout[o : o + r],
            fout[o + m : o + m + r],
            fout[o + 2 * m : o + 2 * m + r],
        )
        il, kl = iout[:r].tolist(), iout[m : m + r].tolist()
        r_p = r_o + r_f
        kind = ("obstacle",) * r_o + ("fixture",) * r_f
        label = []
        if r_o:
            grid = self._pair_names(distances)
            label += [grid[i][k] for i, k in zip(il[:r_o], kl[:r_o], strict=True)]
        if r_f:
            fl = self._fixture_calc.links
            for i, k in zip(il[r_o:r_p], kl[r_o:r_p], strict=True):
                label.append(f"{fl[i].name}|{fixtures[k].label}")
        pair = tuple(zip(il[:r_p], kl[:r_p], strict=True))
        if r_x:
            kind += self_block[0]
            label += self_block[1]
            pair += self_block[6]
        if r_j:
            kind += ("joint",) * r_j
            jl = self._joint_labels
            label += [jl[i][s] for i, s in zip(il[r - r_j :], kl[r - r_j :], strict=True)]
            pair += ((-1, -1),) * r_j
        rows = EvasionRows(kind, tuple(label), d, A, b, bout[:r], pair, witness)
        sol = QPSolution(x, _STATUS[status], slack, bout[m : m + r], it, lam, bound)
        check = "admissible" if ok else "unchecked"  # (admit None: ok False)
        return EvasionResult(x, u_bar, rows, sol, rate, distances, check), ok

    def _pair_names(self, distances: LinkDistances) -> list[list[str]]:
        """The ``"link|obstacle"`` label of every pair of ``distances`` (kept while its links
        and labels stay the same)."""
        key = (distances.links, distances.labels)
        last = self._names_of
        if last is None or last[0] != key:
            grid = [[f"{li.name}|{lab}" for lab in key[1]] for li in key[0]]
            self._names_of = last = (key, grid)
        return last[1]
