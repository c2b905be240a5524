r"""End-effector repulsion f_r (paper §IV-B, eqs 18–22), with an optional velocity-aware escape.

End-effector distance
    The end effector E is a sphere of radius ``ee_radius`` centred at the origin of the robot's
    end-effector frame (``robot.ee_frame``). η_{E,O} is the Coal distance of that sphere to O_k
    (obstacle first, cutoff ρ̄ seeded and tightened with the previous call's witness point when
    the obstacle is the same object), and n_k the unit normal from the obstacle witness point
    to the end effector. Coal is asked about the sphere's centre (a zero-radius sphere, the
    seed grown by r_E) and η_{E,O} = η_centre − r_E: the same distance, fewer octree cells
    visited (see :mod:`hrica.avoidance.link_distances`). An obstacle whose box
    (``Obstacle.bounds``) is farther than ρ̄ from the sphere is not queried (Coal would find
    nothing closer). Beyond ρ̄ (default ρ̄ = ρ,
    where v_mag = v_max/(1 + e^b) ≈ 10⁻⁴ v_max) an obstacle contributes nothing, as the paper
    states for η → ρ̄.

Eqs 18–21
    f_{E,O_k} = v_mag(η_k) d_k          (eq 18, v_mag of eq 19, d_k = n_k by default),
    f_i = Σ_k f_{E,O_k}                  (eq 20),
    f_r = v_mag(η_min) f_i / ‖f_i‖      (eq 21, η_min the closest obstacle's distance),
    and the caller adds f_r to the position law: v_{p,r} = K_p e_p + ṗ_d + f_r (eq 22).

Velocity-aware escape (``velocity_aware=True``)
    The paper changes the direction of the repulsion with ḟ_r so that the end effector escapes
    roughly normal to a fast obstacle's velocity ([8], Flacco et al. 2012) but gives no formula.
    We use the obstacle velocity estimate v_k (``Obstacle.velocity``) as follows. The approach
    speed is a_k = max(0, v_kᵀ n_k) (v_k towards the end effector). The escape direction
    normal to v_k in the plane of n_k and v_k is t_k = (n_k − (n_kᵀ v̂_k) v̂_k)/‖·‖ (t_k = n_k
    when n_k ∥ v_k, a head-on approach, or v_k = 0). A sigmoid of the same shape as eq 19,
    with V̇_r,max (``vdot_max``) and c,

        w_k = 1 / (1 + e^{(1 − 2 a_k / V̇_r,max) c}),

    blends them: d_k = ((1 − w_k) n_k + w_k t_k)/‖·‖. A slow or receding obstacle gives
    w_k ≈ 0 (pure retraction, the default law); an obstacle approaching at V̇_r,max gives
    w_k ≈ 1 (sideways escape). Since t_kᵀ n_k ≥ 0 the escape never moves towards the obstacle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import coal
import numpy as np
from numpy.typing import NDArray

from .._validation import positive
from ..exceptions import InvalidParameterError
from ..obstacles import Obstacle
from ..state import RobotState
from . import cell_grid, primitive_pairs
from .errors import DistanceComputationError
from .link_distances import _SKIP_MARGIN, LinkDistances, _filled, _obstacle_list, _world_box
from .repulsion import logistic, repulsion_magnitude, resultant

__all__ = ["EERepulsionResult", "EndEffectorRepulsion"]


class EERepulsionResult(NamedTuple):
    """What :meth:`EndEffectorRepulsion.compute` returns, n_o obstacles.

    Attributes:
        f_r: Repulsive velocity f_r (eq 21), shape (3,) [m/s]; zeros when no obstacle is in range.
        f_i: Sum of the per-obstacle repulsions (eq 20), shape (3,) [m/s].
        ee_position: End-effector point (centre of the end-effector sphere), shape (3,) [m].
        distances: η_{E,O_k}, shape (n_o,) [m]; ρ̄ for obstacles out of range.
        within: η_{E,O_k} < ρ̄, shape (n_o,).
        contact: η_{E,O_k} ≤ 0, shape (n_o,).
        normals: Unit n_k from the obstacle to the end effector, shape (n_o, 3) (zeros out of
            range).
        directions: Unit directions d_k actually used (= n_k unless velocity-aware), shape (n_o, 3).
        magnitudes: v_mag(η_k) (eq 19), shape (n_o,) [m/s] (0 out of range).
        points_obstacle: Witness points on the obstacles, shape (n_o, 3) [m].
        escape_weights: w_k of the velocity-aware escape, shape (n_o,) (zeros when off).
        closest: Index of the closest obstacle in range, −1 if none.
    """

    f_r: NDArray[np.float64]
    f_i: NDArray[np.float64]
    ee_position: NDArray[np.float64]
    distances: NDArray[np.float64]
    within: NDArray[np.bool_]
    contact: NDArray[np.bool_]
    normals: NDArray[np.float64]
    directions: NDArray[np.float64]
    magnitudes: NDArray[np.float64]
    points_obstacle: NDArray[np.float64]
    escape_weights: NDArray[np.float64]
    closest: int


class EndEffectorRepulsion:
    """The end-effector repulsive velocity of eqs 18–21 (see the module docstring).

    Args:
        v_max: Maximum repulsive speed v_max [m/s] (the paper: 0.35).
        rho: Range of influence ρ [m] (the paper: 0.6).
        b: Slope b of eq 19 (the paper: 9).
        velocity_aware: Use the velocity-aware escape direction.
        vdot_max: V̇_r,max [m/s] of the escape sigmoid (the paper: 1).
        c: Slope c of the escape sigmoid (the paper: 9).
        ee_radius: Radius of the end-effector sphere [m] (> 0).
        rho_bar: Cutoff ρ̄ ≥ ρ [m] beyond which obstacles are ignored (default ρ).
    """

    def __init__(
        self,
        v_max: float = 0.35,
        rho: float = 0.6,
        b: float = 9.0,
        velocity_aware: bool = False,
        vdot_max: float = 1.0,
        c: float = 9.0,
        *,
        ee_radius: float = 0.05,
        rho_bar: float | None = None,
    ) -> None:
        self.v_max = positive(v_max, "v_max")
        self.rho = positive(rho, "rho")
        self.b = positive(b, "b")
        self.velocity_aware = bool(velocity_aware)
        self.vdot_max = positive(vdot_max, "vdot_max")
        self.c = positive(c, "c")
        self.ee_radius = positive(ee_radius, "ee_radius")
        self.rho_bar = self.rho if rho_bar is None else positive(rho_bar, "rho_bar")
        if self.rho_bar < self.rho:
            raise InvalidParameterError(f"rho_bar must be >= rho = {self.rho}, got {rho_bar!r}")
        # the sphere is queried as its centre (a zero-radius sphere) and η_E = η_centre − r_E:
        # the same distance, but Coal's octree traversal prunes cells by the query's box, which
        # is then a point instead of a cube of side 2 r_E
        self._centre = coal.Sphere(0.0)
        self._tf = coal.Transform3s()
        self._request = coal.DistanceRequest()
        self._result = coal.DistanceResult()
        # the compiled pass's inputs for one point link (identity rotation, t = p_e)
        self._shapes = primitive_pairs.ObstacleRows()
        self._G = np.array([[1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]])
        self._link_i = np.zeros((1, 2), dtype=np.int64)
        self._link_f = np.array([[0.0, self.ee_radius, 0.0, 1.0]])  # a point, box padding 0
        self._no_J = np.zeros((6, 0))
        self._no_prev = np.full((1, 3), np.nan)
        self._warm: dict[int, tuple[object, NDArray[np.float64]]] = {}

    def escape_weight(self, approach_speed: NDArray[np.float64]) -> NDArray[np.float64]:
        """w = 1 / (1 + e^{(1 − 2 a / V̇_r,max) c}) of the velocity-aware escape."""
        return logistic(
            (1.0 - 2.0 * np.asarray(approach_speed, dtype=float) / self.vdot_max) * self.c
        )

    def _distance(self, obs: Obstacle, tf: coal.Transform3s, seed: float):
        """One cleared, seeded query, obstacle first: (η of the sphere, p_O as floats, found)."""
        res = self._result
        res.clear()
        res.min_distance = seed + self.ee_radius
        try:
            d = coal.distance(obs.geometry, obs.placement, self._centre, tf, self._request, res)
        except Exception as exc:
            raise DistanceComputationError(
                f"Coal distance failed for the end effector vs obstacle {obs.label!r} "
                f"({type(obs.geometry).__name__}): {exc}",
                "end effector",
                obs.label,
            ) from exc
        d = float(d) - self.ee_radius
        po = res.getNearestPoint1().tolist()
        return d, po, math.isfinite(d) and all(map(math.isfinite, po))

    def _pass(self, p_e, obstacles: Sequence[Obstacle], skip_at: float, distances):
        """The compiled pass of the end-effector sphere against all obstacles (a point of
        radius r_E, no gradient): (status, η_k, p_O as lists), or ``None`` when
        :mod:`hrica.fast` is off."""
        kernel = primitive_pairs.compiled()
        if kernel is None:
            return None
        G = self._G
        G[0, 9:] = p_e
        rows = None if distances is None else primitive_pairs.rows_of(distances.distances)
        if rows is None or len(rows) != len(obstacles):
            rows = self._shapes.build(obstacles)
        status = np.empty((1, len(obstacles)), dtype=np.int8)
        out = np.empty((1, len(obstacles), 10))
        n_coal = kernel(
            G, self._link_i, self._link_f, rows, skip_at * skip_at, self.rho_bar, self._no_J,
            self._no_J, status, out,
        )  # fmt: skip
        if n_coal:  # sensed octrees of their own points: the compiled cell search
            grid_kernel = cell_grid.compiled_grid_pairs()
            for k, obs in enumerate(obstacles):
                grid = cell_grid.cell_grid(obs) if status[0, k] == primitive_pairs.COAL else None
                if grid is None:
                    continue
                prev = self._warm.get(id(obs.geometry))
                bound = self._no_prev.copy()
                if prev is not None and prev[0] is obs.geometry:
                    bound[0] = prev[1]
                grid_kernel(
                    G, self._link_i, self._link_f, k, grid.occ, grid.k0, grid.res,
                    grid.bricks, grid.boxes, self.rho_bar, bound, status, out, self._no_J,
                    self._no_J,
                )  # fmt: skip
        return status[0].tolist(), out[0, :, 0].tolist(), out[0, :, 4:7].tolist()

    def compute(
        self,
        state: RobotState,
        obstacles: Sequence[Obstacle],
        distances: LinkDistances | None = None,
    ) -> EERepulsionResult:
        """f_r and the per-obstacle terms at the state's configuration.

        ``distances``: this cycle's link distances to the same ``obstacles`` (optional; the
        controller passes its own): the compiled pass then reuses their obstacle rows.

        Raises:
            InvalidParameterError: an entry that is not an :class:`~hrica.obstacles.Obstacle`.
            DistanceComputationError: Coal failed on an obstacle.
        """
        obstacles = _obstacle_list(obstacles)
        n_o = len(obstacles)
        p_e = state.ee_position
        pe = p_e.tolist()
        pe0, pe1, pe2 = pe
        tf = self._tf
        tf.setTranslation(p_e)
        rho_bar, r_e = self.rho_bar, self.ee_radius
        skip_at = rho_bar + r_e + _SKIP_MARGIN  # box gap of the centre vs ρ̄ + r_E
        dist = _filled((n_o,), rho_bar)
        within = np.zeros(n_o, dtype=bool)
        normals = np.zeros((n_o, 3))
        p_obs = np.zeros((n_o, 3))
        warm: dict[int, tuple[object, list[float]]] = {}
        near: list[tuple[int, float, list[float]]] = []  # (k, η_k, n_k) of those in range
        passed = self._pass(p_e, obstacles, skip_at, distances) if n_o else None
        for k, obs in enumerate(obstacles):
            d = math.nan
            if passed is not None:  # the compiled pass measured it or proved it free
                status, d_pass, po_pass = passed
                s_k = status[k]
                if s_k == primitive_pairs.FREE or s_k == primitive_pairs.PRUNED:
                    continue
                if s_k == primitive_pairs.HIT:
                    d, po = d_pass[k], po_pass[k]
            else:
                box = _world_box(obs)
                if box is not None:  # distance of the centre to the box
                    m0, m1, m2, h0, h1, h2 = box
                    g0, g1, g2 = abs(pe0 - m0) - h0, abs(pe1 - m1) - h1, abs(pe2 - m2) - h2
                    g0, g1, g2 = max(g0, 0.0), max(g1, 0.0), max(g2, 0.0)
                    if g0 * g0 + g1 * g1 + g2 * g2 >= skip_at * skip_at:
                        continue  # Coal would find nothing closer than ρ̄
            found = d == d
            if not found:
                # warm start: the previous witness (same obstacle object) bounds the distance
                seed = rho_bar
                prev = self._warm.get(id(obs.geometry))
                if prev is not None and prev[0] is obs.geometry:
                    ub = math.dist(pe, prev[1]) - r_e
                    seed = min(seed, max(ub, 0.0) + 1e-6)
                d, po, found = self._distance(obs, tf, seed)
                if seed < rho_bar and (not found or d >= seed):
                    d, po, found = self._distance(obs, tf, rho_bar)
            if not found or d >= rho_bar:
                continue
            warm[id(obs.geometry)] = (obs.geometry, po)
            v0, v1, v2 = pe0 - po[0], pe1 - po[1], pe2 - po[2]
            nv = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            if d <= 0.0 or nv < 1e-9:  # contact: the octree normal is meaningless
                c = np.asarray(obs.centroid, dtype=float).tolist()
                v0, v1, v2 = pe0 - c[0], pe1 - c[1], pe2 - c[2]
                nv = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            nk = [v0 / nv, v1 / nv, v2 / nv] if nv > 1e-9 else [0.0, 0.0, 1.0]
            normals[k] = nk
            dist[k], within[k], p_obs[k] = d, True, po
            near.append((k, d, nk))
        self._warm = warm
        mags = np.zeros(n_o)
        weights = np.zeros(n_o)
        if self.velocity_aware and near:
            dirs = normals.copy()
            for k, _, _ in near:
                vel = np.asarray(obstacles[k].velocity, dtype=float)
                speed = float(np.linalg.norm(vel))
                if speed < 1e-9:
                    continue
                vh = vel / speed
                t = normals[k] - (normals[k] @ vh) * vh
                nt = float(np.linalg.norm(t))
                if nt < 1e-6:  # head-on approach: no unique sideways direction
                    continue
                w = float(self.escape_weight(max(0.0, float(vel @ normals[k]))))
                d_k = (1.0 - w) * normals[k] + w * t / nt
                dirs[k] = d_k / np.linalg.norm(d_k)
                weights[k] = w
        else:
            dirs = normals.copy()  # d_k = n_k
        # eq 19 at every η_k in range; eqs 20–21: f_i = Σ_k v_mag(η_k) d_k,
        # f_r = v_mag(η_min) f_i / ‖f_i‖
        if near:
            mags[within] = repulsion_magnitude(dist[within], self.v_max, self.rho, self.b)
        f = np.empty(6)
        closest = resultant(within, dist, dirs, mags, f)
        f_i, f_r = f[:3], f[3:]
        contact = within & (dist <= 0.0)
        return EERepulsionResult(
            f_r, f_i, p_e, dist, within, contact, normals, dirs, mags, p_obs, weights, closest
        )
