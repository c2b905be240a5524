r"""Link–obstacle distances η_{L,O}, witness points, normals and the exact gradient ∇η (§IV-A).

For every robot collision object L (a capsule of ``robot.collision_model`` placed at
``state.geometry_placement(i)``) and every obstacle O_k, :class:`LinkDistanceCalculator` gives

- the distance η_{L,O} [m], measured by Coal (``distance="exact"``, the default) or by the
  paper's sphere decomposition (``distance="spheres"``, §V-B step 6: η' = η − r_s);
- the witness points p_O on the obstacle and p_L on the link, and the unit normal
  n = (p_L − p_O)/η pointing from the obstacle to the link;
- the exact analytic gradient ∇η_{L,O}(θ) = J_p(p_L)ᵀ n, shape (n,), with J_p the Jacobian of
  the witness point as a point fixed to the link's body.

Exact distances
    Coal is always called with the obstacle first (``coal-facts.md``: with the octree second the
    witness labels are wrong), a cleared ``DistanceResult`` per query (a reused result returns a
    stale negative value after a penetration) and the cutoff η_lim seeded into
    ``result.min_distance`` so that the octree traversal is pruned. When nothing is closer than
    the cutoff Coal returns the cutoff itself with NaN witness points: the pair is reported as
    *free* (``within`` False, distance η_lim, zero normal and gradient). The seed is tightened
    further with the previous cycle's witness cell (``warm_start``): the distance from the link
    to that cell's witness point is an upper bound of the octree distance as long as the
    obstacle is the same object, so the traversal only visits cells that can be closer.

    Before any query, a pair whose boxes are farther apart than η_lim is skipped as free: the
    axis-aligned box of the capsule (segment box grown by r) against ``Obstacle.bounds`` (the
    box of the octree cells, set by ``Obstacle.from_points``). The box distance is a lower
    bound of η, so Coal would have answered "nothing closer than η_lim" for such a pair: the
    result is the same, without the call. If Coal fails on some pair of an obstacle and the
    sphere fallback takes over, that obstacle's skipped pairs are measured by spheres too.

    A capsule link is the set of points within r of its axis segment (a sphere: of its centre),
    so Coal is asked about the axis (a zero-radius ``coal.Capsule`` / ``coal.Sphere``) with the
    seed grown by r, and η = η_axis − r, p_L = p_axis − r n. The distance and witnesses are
    those of the full capsule (to 1e-13 m, tested against Coal's own capsule query), but the
    octree traversal, which prunes cells by the query shape's axis-aligned box, visits fewer
    cells: the axis' box is r smaller on every side (≈ 40 % less time per seeded query).

    Octree distances are **conservative**: a cell is a box of side ``resolution``, so the
    distance to the cell underestimates the distance to the points by up to
    ``resolution · √3`` — the safe side.

Compiled path (:mod:`hrica.fast` on)
    One compiled pass over all pairs (:mod:`~hrica.avoidance.primitive_pairs`) does the box
    test for every obstacle (known shapes have bounds too) and measures capsule and sphere
    links against sphere, capsule and box obstacles in closed form; sensed octrees of their own
    points are measured on their cells by :mod:`~hrica.avoidance.cell_grid`. Both give Coal's
    distance and witnesses (tested to 1e-9 m; exact where Coal's GJK stops at its tolerance,
    ≈ 3e-7 m at worst per cell). What they leave — other shapes (cylinders, convex hulls,
    moved octrees), links that are not capsules and contacts — goes through Coal as described
    above. With the switch off every pair goes through Coal (the results of hrica ≤ 0.1).

Contact
    η ≤ 0 is reported as contact (``contact`` True), never as a penetration depth: against an
    octree Coal stops at the first penetrating cell and its normal is meaningless. The normal of
    an octree contact is replaced by the direction from the obstacle centroid to the closest
    point of the link segment, and the gradient is taken at that point; values stay finite.

Static objects (on the universe joint 0, e.g. the DIA10 base column) cannot move, their
gradient is zero: they are not measured and are listed in :attr:`LinkDistances.skipped`.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from .._validation import positive
from ..exceptions import InvalidParameterError
from ..geometry.closest import closest_segment_point, distance_of
from ..obstacles import Obstacle
from ..robots.robot import Robot
from ..state import RobotState
from . import cell_grid, primitive_pairs
from .errors import DistanceComputationError
from .sphere_distance import SphereDistance

__all__ = [
    "DistanceMethod",
    "LinkDistanceCalculator",
    "LinkDistances",
    "LinkInfo",
    "link_distances",
]

DistanceMethod = Literal["exact", "spheres"]
_METHODS = ("exact", "spheres")
_WARM_MARGIN = 1e-6  # [m] added to the warm-start upper bound so Coal finds the cell again
_SKIP_MARGIN = 1e-6  # [m] a pair is skipped when its boxes are ≥ η_lim + this apart
_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


@dataclass(frozen=True)
class LinkInfo:
    """A robot collision object that is measured.

    Attributes:
        name: Name of the geometry object.
        geometry: Its index in ``robot.collision_model``.
        joint: Index of the Pinocchio joint that moves it (> 0).
    """

    name: str
    geometry: int
    joint: int


class LinkDistances(NamedTuple):
    """Distances of all measured links to all obstacles, n_l links × n_o obstacles.

    Pairs with nothing closer than η_lim are *free*: ``within`` False, distance η_lim (a lower
    bound of the true distance) and zero points, normal and gradient.

    Attributes:
        links: The measured links (movable collision objects), n_l entries.
        skipped: Names of the static collision objects (universe joint) not measured.
        labels: Obstacle labels, n_o entries.
        eta_lim: The cutoff η_lim [m].
        distances: η_{L,O}, shape (n_l, n_o) [m]; ≤ 0 means contact.
        within: A witness closer than η_lim was found, shape (n_l, n_o).
        contact: η ≤ 0, shape (n_l, n_o).
        points_link: Witness points p_L on the links, shape (n_l, n_o, 3) [m].
        points_obstacle: Witness points p_O on the obstacles, shape (n_l, n_o, 3) [m].
        normals: Unit normals n from obstacle to link, shape (n_l, n_o, 3).
        gradients: ∇η = J_p(p_L)ᵀ n, shape (n_l, n_o, n) [m/rad].
        methods: How each pair was measured (``"exact"`` or ``"spheres"``), shape (n_l, n_o).
    """

    links: tuple[LinkInfo, ...]
    skipped: tuple[str, ...]
    labels: tuple[str, ...]
    eta_lim: float
    distances: NDArray[np.float64]
    within: NDArray[np.bool_]
    contact: NDArray[np.bool_]
    points_link: NDArray[np.float64]
    points_obstacle: NDArray[np.float64]
    normals: NDArray[np.float64]
    gradients: NDArray[np.float64]
    methods: NDArray[np.str_]

    @property
    def min_distance(self) -> float:
        """Smallest η over all pairs [m] (η_lim when all pairs are free or there are none)."""
        return float(self.distances.min()) if self.distances.size else self.eta_lim

    def nearest_in_range(self) -> NDArray[np.float64]:
        """Distance of each link to its closest obstacle within η_lim, shape (n_l,) [m]
        (``inf`` for a link with nothing in range)."""
        if not self.within.any():
            return np.full(len(self.links), np.inf)
        return np.where(self.within, self.distances, np.inf).min(axis=1)

    def link_min_distances(self) -> NDArray[np.float64]:
        """Distance of each link to its closest obstacle, shape (n_l,) [m]."""
        if self.distances.shape[1] == 0:
            return np.full(len(self.links), self.eta_lim)
        return self.distances.min(axis=1)


class LinkDistanceCalculator:
    """Reusable link–obstacle distance computation for one robot (see the module docstring).

    Holds one ``coal.DistanceRequest`` and ``coal.DistanceResult`` (cleared before each
    query), the warm-start witnesses of the previous call and the sphere method's KD-trees.

    Args:
        robot: The robot whose collision capsules are measured.
        eta_lim: Cutoff η_lim [m] (> 0): pairs farther apart are free.
        distance: ``"exact"`` (Coal) or ``"spheres"`` (the paper's spheres, step 6). In sphere
            mode, obstacles without points (known shapes) and links that are not capsules are
            still measured by Coal.
        lam: λ of the sphere decomposition (intervals per link); ``None`` picks
            λ = ⌈ℓ / r⌉ per link, so that r_s ≤ r·√(5/4).
        seed_cutoff: Seed Coal with the cutoff (turn off only to measure what it saves).
        warm_start: Tighten the seed with the previous call's witness cell.
        fallback: In exact mode, when Coal raises on a pair of a sensed obstacle, warn and use
            the sphere method for it instead of raising.
    """

    def __init__(
        self,
        robot: Robot,
        eta_lim: float = 0.6,
        *,
        distance: DistanceMethod = "exact",
        lam: int | None = None,
        seed_cutoff: bool = True,
        warm_start: bool = True,
        fallback: bool = True,
    ) -> None:
        if distance not in _METHODS:
            raise InvalidParameterError(
                f"distance must be one of {', '.join(_METHODS)}, got {distance!r}"
            )
        self.robot = robot
        self.eta_lim = positive(eta_lim, "eta_lim")
        self.distance: DistanceMethod = distance
        self.seed_cutoff = bool(seed_cutoff)
        self.warm_start = bool(warm_start) and self.seed_cutoff
        self.fallback = bool(fallback)
        self._spheres = SphereDistance(self.eta_lim, lam)
        links, skipped = [], []
        for i, go in enumerate(robot.collision_model.geometryObjects):
            if int(go.parentJoint) == 0:
                skipped.append(go.name)
            else:
                links.append(LinkInfo(go.name, i, int(go.parentJoint)))
        self.links: tuple[LinkInfo, ...] = tuple(links)
        self.skipped: tuple[str, ...] = tuple(skipped)
        geoms = [robot.collision_model.geometryObjects[li.geometry].geometry for li in links]
        # (half-length, radius) of the capsule axis of each link (0 for a sphere), None otherwise
        self._kinds: list[tuple[float, float] | None] = []
        for g in geoms:
            if isinstance(g, (coal.Capsule, coal.Cylinder)):
                self._kinds.append((float(g.halfLength), float(g.radius)))
            elif isinstance(g, coal.Sphere):
                self._kinds.append((0.0, float(g.radius)))
            else:
                self._kinds.append(None)
        # what Coal is asked about each link: a capsule (sphere) is the set of points within r of
        # its axis segment (centre), so η = η_axis − r; the axis' box is r smaller on every side
        # than the capsule's, and Coal's octree traversal, which prunes cells by that box, visits
        # fewer of them (≈ 40 % less time per query, same distance and witnesses to 1e-13 m)
        self._axes: list[tuple[coal.CollisionGeometry, float]] = []
        for g in geoms:
            if isinstance(g, coal.Capsule):
                self._axes.append((coal.Capsule(0.0, 2.0 * float(g.halfLength)), float(g.radius)))
            elif isinstance(g, coal.Sphere):
                self._axes.append((coal.Sphere(0.0), float(g.radius)))
            else:
                self._axes.append((g, 0.0))
        self._request = coal.DistanceRequest()
        self._result = coal.DistanceResult()
        self._warm: dict[tuple[int, int], tuple[object, NDArray[np.float64]]] = {}
        self._support = _support_masks(robot.model)
        self._placements: list[pin.SE3] = []
        self._placements_of: object = None
        self._methods = _filled((len(links), 1), distance, "<U7")  # copied per call
        # the closed-form pass (primitive_pairs): per link its geometry row, half-length,
        # radius, box padding, capsule flag and joint
        self._link_i = np.array([[li.geometry, li.joint] for li in links], dtype=np.int64)
        # the closed forms are those of capsules and spheres (a cylinder goes to Coal)
        self._link_f = np.array(
            [
                [k[0], k[1], k[1], 1.0 if isinstance(g, (coal.Capsule, coal.Sphere)) else 0.0]
                if k is not None
                else [0.0, 0.0, 0.0, 0.0]
                for k, g in zip(self._kinds, geoms, strict=True)
            ]
        ).reshape(len(links), 4)
        self._is_cap = self._link_f[:, 3] != 0.0
        self._view: NDArray[np.float64] | None = None
        self._view_of: object = None
        self._shapes = primitive_pairs.ObstacleRows()
        self._grid_prev: dict[int, tuple[object, NDArray[np.float64]]] = {}
        self._no_prev = np.full((len(links), 3), np.nan)
        self._n = robot.nq

    # ------------------------------------------------------------------ public
    def compute(self, state: RobotState, obstacles: Sequence[Obstacle]) -> LinkDistances:
        """Measure every link against every obstacle at the state's configuration.

        Args:
            state: Robot state after :meth:`~hrica.RobotState.update` (same robot).
            obstacles: The obstacles O_k (sensed octrees and known shapes alike).

        Raises:
            InvalidParameterError: a state of another robot or an entry that is not an
                :class:`~hrica.obstacles.Obstacle`.
            DistanceComputationError: Coal failed on a pair and no fallback applies.
        """
        if state.robot is not self.robot and state.robot.name != self.robot.name:
            raise InvalidParameterError(
                f"state is of robot {state.robot.name!r}, calculator of {self.robot.name!r}"
            )
        obstacles = _obstacle_list(obstacles)
        n_l, n_o = len(self.links), len(obstacles)
        kernel = primitive_pairs.compiled()
        if kernel is not None and n_l:
            view = self._placement_view(state)
            if view is not None:
                return self._compute_pass(kernel, view, state, obstacles)
        self._spheres.begin(obstacles)
        if self._placements_of is not state.collision_data:
            # the placement proxies of the measured links (they follow RobotState.update)
            self._placements = [state.collision_data.oMg[li.geometry] for li in self.links]
            self._placements_of = state.collision_data
        status = self._box_status(obstacles)
        dist = _filled((n_l, n_o), self.eta_lim)
        within = np.zeros((n_l, n_o), dtype=bool)
        p_link, p_obs, normals = (np.zeros((n_l, n_o, 3)) for _ in range(3))
        grads = np.zeros((n_l, n_o, state.n))
        return self._finish(state, obstacles, status, True, dist, within, p_link, p_obs, normals,
                            grads)  # fmt: skip

    # ----------------------------------------------------------------- private
    def _placement_view(self, state: RobotState):
        """The (n_g, 12) view of this state's geometry placements (or ``None``)."""
        if self._view_of is not state.collision_data:
            self._view = primitive_pairs.placement_view(state.collision_data.oMg)
            self._view_of = state.collision_data
            self._placements = [state.collision_data.oMg[li.geometry] for li in self.links]
            self._placements_of = state.collision_data
        return self._view

    def _compute_pass(self, kernel, view, state: RobotState, obstacles: list[Obstacle]):
        """The compiled pass over all pairs, then Coal for the pairs it leaves (``COAL``):
        other shapes, links that are not capsules, contacts."""
        self._spheres.begin(obstacles)
        spheres_mode = self.distance == "spheres"
        rows = self._shapes.build(obstacles, spheres_mode)
        lim = self.eta_lim
        skip_at = lim + _SKIP_MARGIN
        n_l, n_o = len(self.links), len(obstacles)
        status = np.empty((n_l, n_o), dtype=np.int8)
        out = np.empty((n_l, n_o, 10 + self._n))
        n_coal = kernel(
            view, self._link_i, self._link_f, rows, skip_at * skip_at, lim, state.data.J,
            self._support, status, out,
        )  # fmt: skip
        if not spheres_mode:  # the end-effector repulsion of this cycle reads the same rows
            primitive_pairs.remember(out, rows)
        dist, p_link, p_obs = out[:, :, 0], out[:, :, 1:4], out[:, :, 4:7]
        normals, grads = out[:, :, 7:10], out[:, :, 10:]
        if n_coal:  # sensed octrees of their own points: the compiled cell search
            n_coal = self._grid_pass(view, state, obstacles, status, out, n_coal)
        within = status == primitive_pairs.HIT
        return self._finish(state, obstacles, status, n_coal, dist, within, p_link, p_obs,
                            normals, grads)  # fmt: skip

    def _box_status(self, obstacles: list[Obstacle]) -> NDArray[np.int8]:
        """``PRUNED`` for the pairs whose boxes are ≥ η_lim apart (the exact path's box test,
        capsule links only), ``COAL`` for the others: the interpreted counterpart of the
        compiled pass's prune."""
        status = _filled((len(self.links), len(obstacles)), primitive_pairs.COAL, np.int8)
        if self.distance == "spheres":
            return status
        # per axis, two boxes are |c − m| − e_L − e_O apart
        boxes = [_world_box(o) for o in obstacles]
        skip_at = self.eta_lim + _SKIP_MARGIN
        skip2 = skip_at * skip_at
        for i, kind in enumerate(self._kinds):
            if kind is None:
                continue
            h, r = kind
            r0, r1, r2, _ = self._placements[i].homogeneous.tolist()  # axis z = R[:, 2], centre c
            c0, c1, c2 = r0[3], r1[3], r2[3]
            # half extents of the capsule's box: h |z_i| + r
            e0, e1, e2 = abs(h * r0[2]) + r, abs(h * r1[2]) + r, abs(h * r2[2]) + r
            for k, box in enumerate(boxes):
                if box is None:
                    continue
                m0, m1, m2, f0, f1, f2 = box
                g0 = abs(c0 - m0) - e0 - f0
                g1 = abs(c1 - m1) - e1 - f1
                g2 = abs(c2 - m2) - e2 - f2
                g0 = g0 if g0 > 0.0 else 0.0
                g1 = g1 if g1 > 0.0 else 0.0
                g2 = g2 if g2 > 0.0 else 0.0
                if g0 * g0 + g1 * g1 + g2 * g2 >= skip2:
                    status[i, k] = primitive_pairs.PRUNED  # Coal would find nothing closer
        return status

    def _finish(self, state, obstacles, status, coal_left, dist, within, p_link, p_obs, normals,
                grads):  # fmt: skip
        """Coal for the ``COAL`` pairs (if ``coal_left``), then the :class:`LinkDistances`."""
        n_l, n_o = status.shape
        methods = self._methods.copy() if n_o == 1 else _filled((n_l, n_o), self.distance, "<U7")
        warm: dict[tuple[int, int], tuple[object, list[float]]] = {}
        if self.distance == "spheres":  # known shapes are measured exactly in sphere mode too
            for k, o in enumerate(obstacles):
                if o.points is None:
                    methods[self._is_cap, k] = "exact"
        if coal_left:
            self._coal_pairs(
                state, obstacles, status, dist, within, p_link, p_obs, normals, grads,
                methods, warm,
            )  # fmt: skip
        self._warm = warm
        return LinkDistances(
            self.links, self.skipped, tuple([o.label for o in obstacles]), self.eta_lim, dist,
            within, within & (dist <= 0.0), p_link, p_obs, normals, grads, methods,
        )  # fmt: skip

    def _grid_pass(self, view, state, obstacles, status, out, n_coal) -> int:
        """The cell search of :mod:`~hrica.avoidance.cell_grid` for each octree obstacle
        with pairs left by the primitive pass (warm: last cycle's witnesses bound it);
        returns the number of pairs still left for Coal."""
        kernel = cell_grid.compiled_grid_pairs()
        prev_of = {}
        for k, obs in enumerate(obstacles):
            if self.distance == "spheres" and obs.points is not None:
                continue
            grid = cell_grid.cell_grid(obs)
            if grid is None:
                continue
            entry = self._grid_prev.get(id(obs.geometry))
            if entry is None or entry[0] is not obs.geometry:
                entry = (obs.geometry, self._no_prev.copy())  # witnesses, kept per octree
            prev_of[id(obs.geometry)] = entry
            n_coal -= kernel(
                view, self._link_i, self._link_f, k, grid.occ, grid.k0, grid.res, grid.bricks,
                grid.boxes, self.eta_lim, entry[1], status, out, state.data.J, self._support,
            )  # fmt: skip
            if not n_coal:
                break
        self._grid_prev = prev_of
        return n_coal

    def _coal_pairs(
        self, state, obstacles, status, dist, within, p_link, p_obs, normals, grads, methods,
        warm,
    ) -> None:  # fmt: skip
        """Coal (and its sphere fallback) for the pairs the compiled pass left."""
        hits: list[tuple[int, int, int, list[float], list[float]]] = []
        fell_back: set[int] = set()
        placements = self._placements
        ii, kk = np.nonzero(status == primitive_pairs.COAL)
        for i, k in zip(ii.tolist(), kk.tolist(), strict=True):
            link, oMg, obs = self.links[i], placements[i], obstacles[k]
            seg = self._segment(i, oMg)
            hit, method = self._pair(i, link, seg, oMg, obs, warm)
            if method != self.distance:
                methods[i, k] = method
                if method == "spheres":  # Coal failed: the sphere fallback took over
                    fell_back.add(k)
            if hit is not None:
                self._store(i, k, link, hit, dist, within, p_obs, p_link, normals, hits)
        if fell_back:  # as in the Coal path: spheres for the pruned pairs of such obstacles
            ii, kk = np.nonzero(status == primitive_pairs.PRUNED)
            for i, k in zip(ii.tolist(), kk.tolist(), strict=True):
                if k in fell_back:
                    methods[i, k] = "spheres"
                    hit = self._spheres.pair(_seg_arrays(self._segment(i, placements[i])),
                                             obstacles[k])  # fmt: skip
                    if hit is not None:
                        self._store(
                            i, k, self.links[i], hit, dist, within, p_obs, p_link, normals, hits
                        )
        _gradients(state, hits, grads, self._support)

    def _segment(self, i: int, oMg: pin.SE3):
        """Capsule axis (a, b, r) of link ``i`` as Python floats, or ``None`` (not a capsule)."""
        kind = self._kinds[i]
        if kind is None:
            return None
        h, r = kind
        r0, r1, r2, _ = oMg.homogeneous.tolist()  # one conversion: axis z = R[:, 2], centre
        c0, c1, c2 = r0[3], r1[3], r2[3]
        if h == 0.0:  # a sphere
            return [c0, c1, c2], [c0, c1, c2], r
        z0, z1, z2 = h * r0[2], h * r1[2], h * r2[2]
        return [c0 - z0, c1 - z1, c2 - z2], [c0 + z0, c1 + z1, c2 + z2], r

    @staticmethod
    def _store(i, k, link, hit, dist, within, p_obs, p_link, normals, hits) -> None:
        d, po, pl, nrm = hit
        dist[i, k], within[i, k] = d, True
        p_obs[i, k], p_link[i, k], normals[i, k] = po, pl, nrm
        hits.append((i, k, link.joint, pl, nrm))

    def _pair(self, i, link, seg, oMg, obs, warm):
        """One pair: ``((η, p_O, p_L, n) | None, method)``."""
        use_spheres = self.distance == "spheres" and obs.points is not None and seg is not None
        if use_spheres:
            return self._spheres.pair(_seg_arrays(seg), obs), "spheres"
        try:
            return self._exact(i, link, seg, oMg, obs, warm), "exact"
        except DistanceComputationError as exc:
            if not (self.fallback and obs.points is not None and seg is not None):
                raise
            warnings.warn(
                f"{exc}; using the sphere fallback for this pair",
                RuntimeWarning,
                stacklevel=4,
            )
            return self._spheres.pair(_seg_arrays(seg), obs), "spheres"

    def _query(self, obs: Obstacle, i: int, oMg, link: LinkInfo, seed: float | None):
        """One cleared, optionally seeded Coal query of link ``i``, obstacle first:
        (η, p_O, p_L, found).

        A capsule (sphere) link is queried as its axis segment (centre) and the result moved
        out by the radius r: η = η_axis − r, p_L = p_axis − r n with n = (p_axis − p_O)/η_axis.
        ``found``: η and both witness points are finite (Coal's "nothing closer than the seed"
        answer has NaN witnesses).
        """
        axis, off = self._axes[i]
        res = self._result
        res.clear()
        if seed is not None:
            res.min_distance = seed + off
        try:
            d = coal.distance(obs.geometry, obs.placement, axis, oMg, self._request, res)
        except Exception as exc:  # Coal raises RuntimeError/ValueError/TypeError
            raise _coal_error(link, obs, exc) from exc
        d = float(d)
        po = res.getNearestPoint1().tolist()
        pl = res.getNearestPoint2().tolist()
        # a NaN or inf anywhere fails isfinite of the sum
        found = math.isfinite(d + po[0] + po[1] + po[2] + pl[0] + pl[1] + pl[2])
        if off and found:  # from the axis to the capsule surface
            if d > 0.0:
                f = off / d
                pl = [pl[0] - f * (pl[0] - po[0]), pl[1] - f * (pl[1] - po[1]),
                      pl[2] - f * (pl[2] - po[2])]  # fmt: skip
            d -= off
        return d, po, pl, found

    def _exact(self, i, link, seg, oMg, obs, warm):
        lim = self.eta_lim
        key = (link.geometry, id(obs.geometry))
        seed = lim if self.seed_cutoff else None
        prev = self._warm.get(key) if self.warm_start else None
        if prev is not None and prev[0] is obs.geometry and seg is not None:
            ub = distance_of(*closest_segment_point(seg[0], seg[1], prev[1])) - seg[2]
            seed = min(lim, max(ub, 0.0) + _WARM_MARGIN)
        d, po, pl, found = self._query(obs, i, oMg, link, seed)
        if seed is not None and seed < lim and (not found or d >= seed):
            # the warm bound did not hold (should not happen): redo with the plain cutoff
            d, po, pl, found = self._query(obs, i, oMg, link, lim)
        if not found or d >= lim:
            return None
        warm[key] = (obs.geometry, po)
        if d > 0.0:  # = Coal's normal (p_L − p_O = η n), renormalised
            nrm = [(pl[0] - po[0]) / d, (pl[1] - po[1]) / d, (pl[2] - po[2]) / d]
        else:
            nrm, pl = self._contact(seg, pl, obs)
        return d, po, pl, nrm

    def _contact(self, seg, pl, obs: Obstacle):
        """Normal and link point (lists) of a contact η ≤ 0 of the last query."""
        nrm_c = self._result.normal
        if obs.points is not None or not np.isfinite(nrm_c).all():
            s_arr = None if seg is None else _seg_arrays(seg)
            nv, plv = self._contact_direction(s_arr, np.array(pl), obs)
            return nv.tolist(), plv.tolist()
        return np.array(nrm_c).tolist(), pl

    @staticmethod
    def _contact_direction(seg, pl, obs: Obstacle):
        """Normal and link point for a contact: from the obstacle centroid to the link axis."""
        c = np.asarray(obs.centroid, dtype=float)
        if seg is not None:
            pl = np.array(closest_segment_point(seg[0], seg[1], c)[:3])
        v = pl - c
        nv = float(np.linalg.norm(v))
        if nv < 1e-9:  # the link axis passes through the centroid: push straight up
            return np.array([0.0, 0.0, 1.0]), pl
        return v / nv, pl


def _obstacle_list(obstacles: Sequence[Obstacle]) -> list[Obstacle]:
    """``obstacles`` as a list, each an :class:`~hrica.obstacles.Obstacle` (else raise)."""
    out = list(obstacles)
    for k, o in enumerate(out):
        if not isinstance(o, Obstacle):
            raise InvalidParameterError(
                f"obstacles[{k}] must be a hrica.obstacles.Obstacle, got {type(o).__name__}"
            )
    return out


def _filled(shape: tuple[int, ...], value, dtype=float) -> np.ndarray:
    """``np.full`` without its Python-level overhead (≈ 2.5x cheaper for tiny arrays)."""
    out = np.empty(shape, dtype=dtype)
    out.fill(value)
    return out


def _seg_arrays(seg):
    """(a, b, r) with numpy end points, the form the sphere method and contact code take."""
    return np.array(seg[0]), np.array(seg[1]), seg[2]


def _world_box(obs: Obstacle):
    """Centre m and half extents e of a base-frame box containing the obstacle, as the float
    tuple ``(m0, m1, m2, e0, e1, e2)``, or ``None``. Per axis, a point or box is
    |c − m| − e (− its own half extent) away from it. A sphere, capsule or box gets the box of
    its sizes as they are now (they may change in place)."""
    bounds = primitive_pairs.local_bounds(obs.geometry, obs.bounds)
    if bounds is None:
        return None
    c = 0.5 * (bounds[0] + bounds[1])
    e = 0.5 * (bounds[1] - bounds[0])
    M = obs.placement
    if not M.isIdentity():  # a box in the geometry frame, moved: centre M c, half extents |R| e
        c, e = M.act(c), np.abs(M.rotation) @ e
    return (*c.tolist(), *e.tolist())


def _support_masks(model: pin.Model) -> NDArray[np.float64]:
    """Row j: 1 in the velocity columns of the joints that move joint j, shape (njoints, nv)."""
    masks = np.zeros((model.njoints, model.nv))
    for j in range(1, model.njoints):
        for s in model.supports[j]:
            if s > 0:
                jm = model.joints[s]
                masks[j, jm.idx_v : jm.idx_v + jm.nv] = 1.0
    return masks


def _gradients(state: RobotState, hits, grads: NDArray[np.float64], support) -> None:
    r"""∇η = J_p(p_L)ᵀ n for every pair in range, written into ``grads``.

    With the world-frame joint Jacobian [J_v; J_ω] of ``computeJointJacobians`` (``data.J``:
    the velocity of the body point at the base origin, and the angular velocity), a body point
    p moves with J_p = J_v − Q(p) J_ω, so J_pᵀ n = J_vᵀ n + J_ωᵀ (p × n) = [J_v; J_ω]ᵀ [n; p × n],
    restricted to the columns of the joints that support the link's joint
    (``getJointJacobian`` takes the same columns of ``data.J``).
    """
    if not hits:
        return
    JT = state.data.J.T  # (nv, 6); .dot is the fastest small product for this layout
    for i, k, j, p, n in hits:
        n0, n1, n2 = n
        p0, p1, p2 = p
        w = np.array([n0, n1, n2, p1 * n2 - p2 * n1, p2 * n0 - p0 * n2, p0 * n1 - p1 * n0])
        grads[i, k] = JT.dot(w) * support[j]


def _coal_error(link: LinkInfo, obs: Obstacle, exc: Exception) -> DistanceComputationError:
    """Our error for a Coal failure on one link–obstacle pair."""
    return DistanceComputationError(
        f"Coal distance failed for link {link.name!r} vs obstacle {obs.label!r} "
        f"({type(obs.geometry).__name__}): {exc}",
        link.name,
        obs.label,
    )


def link_distances(
    state: RobotState,
    obstacles: Sequence[Obstacle],
    eta_lim: float = 0.6,
    *,
    distance: DistanceMethod = "exact",
    lam: int | None = None,
) -> LinkDistances:
    """Distances of all movable links of ``state.robot`` to ``obstacles`` (one-off call).

    Builds a :class:`LinkDistanceCalculator` each call; in a control loop keep one instead
    (it reuses the Coal request/result and warm-starts the cutoff).
    """
    calc = LinkDistanceCalculator(state.robot, eta_lim, distance=distance, lam=lam)
    return calc.compute(state, obstacles)
