r"""Obstacles O_k: what the perception produces and the avoidance measures distances to.

An obstacle is a Coal collision geometry with a placement in the robot base frame. Sensed
obstacles (clusters of the filtered point cloud) are ``coal.OcTree``\ s built from their points
(identity placement); known obstacles of the partially known workplace (paper §II: a table, a
fixture) are primitive Coal shapes. Both kinds enter the same sums over k (eqs 16, 20).

Whether an obstacle may be a person (``human``) matters to the speed and separation monitor
(:mod:`hrica.safety.ssm`): a person may walk toward the robot at 1.6 m/s, a known fixture (a
table) cannot. ``human=None`` (the default) means "unknown": sensed clusters (``points`` not
None) are then treated as possibly human, known shapes as fixtures; pass ``human=True`` for a
person given as a known shape (e.g. ground-truth body capsules), ``human=False`` for a sensed
object known not to be one.

Octree distances are conservative: a cell is a box, so the distance to the cell underestimates
the distance to the real points by up to ``resolution · √3`` (the safe side).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from ._validation import as_points, as_vector, positive
from .exceptions import InvalidParameterError
from .obstacle_checks import checked_placement, validate_obstacle

__all__ = ["Obstacle"]


@dataclass
class Obstacle:
    """One obstacle O_k in the robot base frame.

    Attributes:
        geometry: Coal geometry (``coal.OcTree`` for sensed clusters, a primitive for known ones).
        placement: Pose of the geometry in the base frame (identity for octrees).
        centroid: Centre of the obstacle, shape (3,) [m].
        velocity: Estimated linear velocity, shape (3,) [m/s] (zeros when unknown).
        points: The points it was built from, shape (N, 3) [m], or ``None`` for known shapes.
        resolution: Octree cell size [m] (``None`` for exact shapes): distances to it are
            conservative by up to ``resolution · √3``.
        label: A name for logs and views (``"cluster 0"``, ``"table"``).
        stamp: Capture time of the data it comes from [s].
        bounds: Corners ``[min, max]`` of a box in the geometry's frame (the base frame for
            the identity placement of :meth:`from_points`) that contains every octree cell,
            shape (2, 3) [m] (the points' box grown by one ``resolution``), or ``None`` when
            unknown. Set by :meth:`from_points`, and by :meth:`from_shape` / :meth:`from_mesh`
            (the shape's own box, Coal's local AABB; ``None`` for planes and half-spaces); the
            avoidance skips a link whose bounding box is farther than the cutoff from it.
        human: True: a person (or possibly one), False: not a person (a fixture, a part),
            None: unknown — see :attr:`is_human`.
    """

    geometry: coal.CollisionGeometry
    placement: pin.SE3 = field(default_factory=pin.SE3.Identity)
    centroid: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    velocity: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    points: NDArray[np.float64] | None = None
    resolution: float | None = None
    label: str = "obstacle"
    stamp: float = 0.0
    bounds: NDArray[np.float64] | None = None
    human: bool | None = None

    def __post_init__(self) -> None:
        # Coal segfaults on a None geometry: refuse anything that is not a Coal geometry
        if not isinstance(self.geometry, coal.CollisionGeometry):
            raise InvalidParameterError(
                f"geometry must be a Coal collision geometry (coal.OcTree, coal.Sphere, "
                f"coal.Box, coal.Capsule, ...), got {type(self.geometry).__name__}"
            )
        if not isinstance(self.placement, pin.SE3):
            raise InvalidParameterError(
                f"placement must be a pinocchio.SE3, got {type(self.placement).__name__}"
            )
        if self.bounds is not None:
            b = np.asarray(self.bounds, dtype=np.float64)
            if b.shape != (2, 3) or not np.isfinite(b).all() or not (b[0] <= b[1]).all():
                raise InvalidParameterError(
                    f"bounds must be finite [min, max] corners, shape (2, 3) with min <= max, "
                    f"got {np.asarray(self.bounds).tolist()!r}"
                )
            self.bounds = b
        if self.human is not None:
            if not isinstance(self.human, (bool, np.bool_)):
                raise InvalidParameterError(
                    f"human must be True (a person), False (not a person) or None (unknown: "
                    f"sensed clusters count as possibly human, known shapes as fixtures), got "
                    f"{self.human!r} of type {type(self.human).__name__}"
                )
            self.human = bool(self.human)
        self._checked = validate_obstacle(self)  # sizes, placement, cells (obstacle_checks)
        if self.points is not None and isinstance(self.geometry, coal.OcTree):
            _sensed_index(self)

    @property
    def is_sensed(self) -> bool:
        """True for a point-cloud octree, False for a known shape."""
        return self.points is not None

    @property
    def is_human(self) -> bool:
        """True if the obstacle may be a person: :attr:`human` if given, else :attr:`is_sensed`
        (a sensed cluster may be anyone; a known shape is a fixture unless declared human)."""
        return self.is_sensed if self.human is None else self.human

    @classmethod
    def from_points(
        cls,
        points: ArrayLike,
        resolution: float = 0.02,
        *,
        velocity: ArrayLike | None = None,
        label: str = "cluster",
        stamp: float = 0.0,
        human: bool | None = None,
    ) -> Obstacle:
        """A sensed obstacle: a ``coal.OcTree`` of ``points`` (N, 3) [m] at ``resolution`` [m].

        Raises:
            InvalidParameterError: no points, non-finite points or a resolution ≤ 0.
        """
        pts = np.ascontiguousarray(as_points(points, "points", empty=False))
        res = positive(resolution, "resolution")
        vel = np.zeros(3) if velocity is None else as_vector(velocity, 3, "velocity")
        octree = coal.makeOctree(pts, res)  # its bounds: from the points (_sensed_index)
        return cls(octree, pin.SE3.Identity(), pts.mean(axis=0), vel, pts, res, label, stamp,
                   None, human)  # fmt: skip

    @classmethod
    def from_mesh(
        cls,
        mesh: coal.BVHModelBase,
        placement: pin.SE3 | None = None,
        *,
        velocity: ArrayLike | None = None,
        label: str = "known mesh",
        stamp: float = 0.0,
        human: bool | None = None,
    ) -> Obstacle:
        """A known mesh obstacle, replaced by its convex hull (``coal.Convex``, via qhull).

        Mesh-vs-octree queries cost ≈ 16 ms (``coal-facts.md``); a convex hull ≈ 0.5 ms. The hull
        encloses the mesh, so distances to it are conservative (never larger than to the mesh).

        Raises:
            InvalidParameterError: not a Coal mesh, or qhull fails (e.g. flat or degenerate).
        """
        if not isinstance(mesh, coal.BVHModelBase):
            raise InvalidParameterError(
                f"from_mesh takes a Coal BVH mesh, got {type(mesh).__name__}; use from_shape"
            )
        try:
            mesh.buildConvexHull(True, "Qt")
            hull = mesh.convex
        except Exception as exc:  # qhull errors come through as RuntimeError
            raise InvalidParameterError(f"cannot build the convex hull of the mesh: {exc}") from exc
        if hull is None:
            raise InvalidParameterError("cannot build the convex hull of the mesh (degenerate?)")
        return cls.from_shape(
            hull, placement, velocity=velocity, label=label, stamp=stamp, human=human
        )

    @classmethod
    def from_shape(
        cls,
        shape: coal.CollisionGeometry,
        placement: pin.SE3 | None = None,
        *,
        velocity: ArrayLike | None = None,
        label: str = "known",
        stamp: float = 0.0,
        human: bool | None = None,
    ) -> Obstacle:
        """A known obstacle: a Coal primitive (sphere, box, capsule, plane, convex hull).

        A fixture unless ``human=True`` (see :attr:`is_human`)."""
        if isinstance(shape, coal.BVHModelBase):
            raise InvalidParameterError(
                "mesh obstacles are too slow to query (≈16 ms against an octree); convert the "
                "mesh to its convex hull first (mesh.buildConvexHull(True, 'Qt'); "
                "mesh.convex) or give a primitive"
            )
        M = checked_placement(placement)
        vel = np.zeros(3) if velocity is None else as_vector(velocity, 3, "velocity")
        return cls(
            shape, M, M.translation.copy(), vel, None, None, label, stamp, _shape_bounds(shape),
            human,
        )  # fmt: skip


def _sensed_index(obs: Obstacle) -> None:
    """Bounds of a sensed octree from its points (when not given), and its cell grid for the
    compiled distances (:mod:`hrica.avoidance.cell_grid`, when :mod:`hrica.fast` is on): built
    here, with the octree, rather than in the control loop's first cycle after a new frame."""
    pts = np.asarray(obs.points)
    res = obs.resolution
    if res is None or pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        return
    if obs.bounds is None and np.isfinite(pts).all():
        # a point lies in its cell, and a cell is within one resolution of it along each axis
        obs.bounds = np.array([pts.min(axis=0) - res, pts.max(axis=0) + res])
    from . import fast

    if fast.enabled():
        from .avoidance.cell_grid import cell_grid

        cell_grid(obs)


_BOUNDS_MAX = 1e6  # [m] a shape with a larger box (a plane, a half-space) gets no bounds


def _shape_bounds(shape: coal.CollisionGeometry) -> NDArray[np.float64] | None:
    """Corners of the shape's own box in its frame (Coal's local AABB), shape (2, 3) [m], or
    ``None`` for unbounded shapes. Placed by ``Obstacle.placement`` each cycle, so the box
    follows the shape when it moves."""
    try:
        shape.computeLocalAABB()
        box = np.array([shape.aabb_local.min_, shape.aabb_local.max_], dtype=np.float64)
    except Exception:  # a geometry without a local box
        return None
    if not (
        np.isfinite(box).all() and np.abs(box).max() < _BOUNDS_MAX and (box[0] <= box[1]).all()
    ):
        return None
    return box
