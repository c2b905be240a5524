r"""Validation of obstacles O_k: at construction, and again where they enter the controller.

An obstacle that Coal cannot measure does not raise inside Coal: a sphere of radius NaN or
−1, a NaN placement or an octree without occupied cells all come back as "nothing within
η_lim", so the avoidance would silently switch off for it. Hence two checks:

* :func:`validate_obstacle` — the full check, once, when an
  :class:`~hrica.obstacles.Obstacle` is made: a known geometry kind, finite sizes > 0 (a
  capsule's or cylinder's half length ≥ 0), a finite placement with a rotation R ∈ SO(3)
  (‖RᵀR − I‖ ≤ 10⁻⁶, det R > 0), a finite centroid (3,), velocity (3,) [m/s] and stamp [s],
  and, for an octree, at least one occupied cell.
* :func:`recheck_obstacles` — the cheap check of every control cycle (a few µs per
  obstacle): the same sizes and a finite placement, velocity and centroid, so a shape
  mutated after construction (``sphere.radius = nan``, ``octree.setOccupancyThres(1.0)``)
  raises instead of vanishing. An octree whose node count or occupancy thresholds changed
  raises too (new thresholds turn cells free); a geometry replaced by another object gets
  the full check.

Both raise :class:`~hrica.exceptions.InvalidObstacleError` naming the obstacle (its label
and its index in the list) and what is valid.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING, Any, NamedTuple

import coal
import numpy as np
import pinocchio as pin

from .exceptions import InvalidObstacleError

if TYPE_CHECKING:
    from .obstacles import Obstacle

__all__ = ["KNOWN_GEOMETRIES", "checked_placement", "recheck_obstacles", "validate_obstacle"]

#: Coal geometry kinds an obstacle may have (names as in the error messages).
KNOWN_GEOMETRIES = (
    "OcTree", "Sphere", "Box", "Capsule", "Cylinder", "Cone", "Ellipsoid", "Convex", "Plane",
    "Halfspace", "TriangleP", "BVHModel (mesh)",
)  # fmt: skip


def _pos(x: float) -> bool:
    """0 < x < inf (False for NaN)."""
    return 0.0 < x < math.inf


def _finite_array(a: Any) -> bool:
    """All entries finite."""
    return bool(np.isfinite(np.asarray(a, dtype=np.float64)).all())


def _sphere(g: coal.Sphere) -> str | None:
    return None if _pos(g.radius) else f"radius must be finite and > 0 [m], got {g.radius!r}"


def _three(what: str, v: Any) -> str | None:
    if _pos(float(v[0])) and _pos(float(v[1])) and _pos(float(v[2])):
        return None
    return f"{what} must be finite and > 0 [m], got {v.tolist()!r}"


def _round(g: coal.Capsule) -> str | None:
    """Capsule, cylinder, cone: radius > 0, half length ≥ 0 (> 0 for a cone)."""
    r, h = g.radius, g.halfLength
    if _pos(r) and (_pos(h) if type(g) is coal.Cone else 0.0 <= h < math.inf):
        return None
    return f"radius and half length must be finite and > 0 [m], got radius {r!r}, halfLength {h!r}"


def _plane(g: coal.Plane) -> str | None:
    n = np.asarray(g.n, dtype=np.float64)
    nn = float(n @ n)
    if math.isfinite(nn + g.d) and abs(nn - 1.0) <= 1e-6:
        return None
    return f"normal n must be a finite unit vector and d finite, got n {n.tolist()!r}, d {g.d!r}"


def _convex(g: coal.ConvexBase) -> str | None:
    if g.num_points == 0:
        return "convex hull has no vertices"
    if not _finite_array(g.points()):
        return "convex hull has non-finite vertices"
    return None


def _triangle(g: coal.TriangleP) -> str | None:
    if _finite_array((g.a, g.b, g.c)):
        return None
    return "triangle has non-finite vertices"


def _mesh(g: coal.BVHModelBase) -> str | None:
    return None if g.num_vertices > 0 else "mesh has no vertices"


def _octree(g: coal.OcTree) -> str | None:
    if not _pos(g.getResolution()):
        return f"octree resolution must be finite and > 0 [m], got {g.getResolution()!r}"
    return None


def _checker(g: coal.CollisionGeometry) -> Callable[[Any], str | None] | None:
    """The size check of ``g``'s kind, or None for an unknown kind."""
    for kind, check in _CHECKS:
        if isinstance(g, kind):
            return check
    return None


_CHECKS: tuple[tuple[type, Callable[[Any], str | None]], ...] = (
    (coal.OcTree, _octree),
    (coal.Sphere, _sphere),
    (coal.Box, lambda g: _three("half sides", g.halfSide)),
    (coal.Capsule, _round),
    (coal.Cylinder, _round),
    (coal.Cone, _round),
    (coal.Ellipsoid, lambda g: _three("radii", g.radii)),
    (coal.ConvexBase, _convex),
    (coal.Halfspace, _plane),
    (coal.Plane, _plane),
    (coal.TriangleP, _triangle),
    (coal.BVHModelBase, _mesh),
)


def _octree_key(g: coal.OcTree) -> tuple[float, ...]:
    """What must not change for the occupied-cell count to stay valid (O(1))."""
    return (g.size(), g.getOccupancyThres(), g.getFreeThres(), g.getDefaultOccupancy())


def _has_occupied_cells(g: coal.OcTree) -> bool:
    """At least one cell reads as occupied.

    O(1) for an octree with nodes and an occupancy threshold ≤ 0.5: ``coal.makeOctree``
    only inserts hits (occupancy ≥ 0.7 per cell), so every leaf of such a tree is occupied;
    otherwise the cells are counted (``toBoxes``, O(cells): ≈ 0.2 ms for 300 cells).
    """
    if g.size() == 0:
        return False
    if g.getOccupancyThres() <= 0.5:
        return True
    return len(g.toBoxes()) > 0


class _Checked(NamedTuple):
    """What :func:`validate_obstacle` found, kept on the obstacle for the cheap re-check."""

    geometry: coal.CollisionGeometry
    check: Callable[[Any], str | None]
    octree_key: tuple[float, ...] | None


def _fail(obs: Obstacle, what: str, index: int | None = None) -> InvalidObstacleError:
    where = f"obstacles[{index}] " if index is not None else ""
    return InvalidObstacleError(
        f"{where}obstacle {obs.label!r} ({type(obs.geometry).__name__}): {what}"
    )


def checked_placement(placement: Any) -> pin.SE3:
    """``placement`` as a ``pin.SE3`` (None: identity): finite, with R ∈ SO(3).

    Raises:
        InvalidObstacleError: not a ``pin.SE3``, non-finite, or R not a rotation.
    """
    if placement is None:
        return pin.SE3.Identity()
    if not isinstance(placement, pin.SE3):
        raise InvalidObstacleError(
            f"placement must be a pinocchio.SE3 (the pose of the shape in the base frame), got "
            f"{type(placement).__name__} {placement!r}; for a position p [m] pass "
            f"pin.SE3(np.eye(3), np.array(p))"
        )
    M = pin.SE3(placement)
    problem = _placement_problem(M, full=True)
    if problem is not None:
        raise InvalidObstacleError(problem)
    return M


def _placement_problem(M: Any, *, full: bool) -> str | None:
    if not isinstance(M, pin.SE3):
        return f"placement must be a pinocchio.SE3, got {type(M).__name__}"
    H = M.homogeneous
    r0, r1, r2, _ = H.tolist()  # Python floats: cheaper than numpy calls on a 4×4
    if not full and math.isfinite(sum(r0) + sum(r1) + sum(r2)):
        return None  # (a sum overflowing to inf falls through to the exact test)
    if not _finite_array(H):
        return f"placement must be finite, got translation {M.translation.tolist()!r}"
    if full:
        R = H[:3, :3]
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) <= 0:
            return "placement rotation is not a rotation matrix (RᵀR ≠ I or det R ≤ 0)"
    return None


def _vector_problem(obs: Obstacle) -> str | None:
    for name in ("centroid", "velocity"):
        v = getattr(obs, name)
        if not (type(v) is np.ndarray and v.shape == (3,) and math.isfinite(sum(v.tolist()))):
            try:
                a = np.asarray(v, dtype=np.float64)
            except (TypeError, ValueError):
                return f"{name} must be a finite vector (3,), got {v!r}"
            if a.shape != (3,) or not _finite_array(a):
                return f"{name} must be a finite vector (3,), got {np.asarray(v).tolist()!r}"
    return None


def validate_obstacle(obs: Obstacle) -> _Checked:
    """The full check of one obstacle (see the module docstring); returns what the cheap
    re-check needs.

    Raises:
        InvalidObstacleError: what is wrong and what is valid.
    """
    g = obs.geometry
    check = _checker(g)
    if check is None:
        raise _fail(obs, f"unknown geometry kind; valid kinds: {', '.join(KNOWN_GEOMETRIES)}")
    problem = check(g) or _placement_problem(obs.placement, full=True)
    if problem is None:
        problem = _vector_problem(obs)
    if problem is None and not (isinstance(obs.stamp, (int, float)) and math.isfinite(obs.stamp)):
        problem = f"stamp must be a finite time [s], got {obs.stamp!r}"
    if problem is not None:
        raise _fail(obs, problem)
    key = None
    if isinstance(g, coal.OcTree):
        if not _has_occupied_cells(g):
            raise _fail(
                obs,
                "octree has no occupied cells (it would be invisible to the distance "
                "computation); build it from points with Obstacle.from_points",
            )
        key = _octree_key(g)
    return _Checked(g, check, key)


_OBSTACLE: type | None = None  # hrica.obstacles.Obstacle, imported on first use (no cycle)


def recheck_obstacles(obstacles: Iterable[Any]) -> list[Obstacle]:
    """The cheap per-cycle check of the obstacles entering the controller, as a list.

    Raises:
        InvalidObstacleError: an entry that is not an ``Obstacle``, or one that became
            unmeasurable since it was made (which entry, which obstacle, what is wrong).
    """
    global _OBSTACLE
    if _OBSTACLE is None:
        from .obstacles import Obstacle

        _OBSTACLE = Obstacle
    out = obstacles if type(obstacles) is list else list(obstacles)
    for k, obs in enumerate(out):
        if type(obs) is not _OBSTACLE and not isinstance(obs, _OBSTACLE):
            raise InvalidObstacleError(
                f"obstacles[{k}] must be a hrica.obstacles.Obstacle (Obstacle.from_points, "
                f"from_shape or from_mesh), got {type(obs).__name__}"
            )
        rec = obs.__dict__.get("_checked")
        g = obs.geometry
        if rec is None or rec.geometry is not g:
            try:
                obs._checked = validate_obstacle(obs)
            except InvalidObstacleError as exc:
                raise InvalidObstacleError(f"obstacles[{k}] {exc}") from None
            continue
        problem = rec.check(g)
        if problem is None and rec.octree_key is not None and _octree_key(g) != rec.octree_key:
            # new thresholds turn cells free (0.6 already loses some of makeOctree's cells)
            empty = "" if _has_occupied_cells(g) else ": it has no occupied cells any more"
            problem = (
                f"octree changed after construction (node count or occupancy thresholds)"
                f"{empty}; make a new Obstacle from the points"
            )
        if problem is None:
            problem = _placement_problem(obs.placement, full=False) or _vector_problem(obs)
        if problem is not None:
            raise _fail(obs, problem, k)
    return out
