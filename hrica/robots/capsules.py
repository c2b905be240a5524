"""Collision capsules: the geometry hrica measures distances with.

URDF has no capsule primitive, so capsules are written as a cylinder plus two end spheres
(our DIA10, Franka's ``panda_collision.urdf``). :func:`capsulize` merges each such triple
into one ``coal.Capsule``; spheres that are not the end of a cylinder stay spheres.
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

__all__ = ["Capsule", "capsulize", "segment_of"]


@dataclass(frozen=True)
class Capsule:
    """A capsule in the world frame: the points within ``radius`` of the segment ``a``–``b``.

    Attributes:
        name: Name of the geometry object it comes from.
        joint: Index of the Pinocchio joint that moves it.
        geometry: Index of the object in the collision model.
        a: First segment end point, shape (3,) [m].
        b: Second segment end point, shape (3,) [m].
        radius: Radius [m].
    """

    name: str
    joint: int
    geometry: int
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    radius: float

    @property
    def length(self) -> float:
        """Segment length ℓ = ‖b − a‖ [m]."""
        return float(np.linalg.norm(self.b - self.a))


def segment_of(
    shape: coal.CollisionGeometry, placement: pin.SE3
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Return the segment end points and radius of a capsule, cylinder or sphere.

    A cylinder is returned as the capsule that encloses it; other shapes give ``None``.
    """
    if isinstance(shape, (coal.Capsule, coal.Cylinder)):
        h = shape.halfLength
        axis = placement.rotation[:, 2]
        c = placement.translation
        return c - h * axis, c + h * axis, float(shape.radius)
    if isinstance(shape, coal.Sphere):
        c = placement.translation.copy()
        return c, c.copy(), float(shape.radius)
    return None


def capsulize(geom_model: pin.GeometryModel, tol: float = 1e-4) -> pin.GeometryModel:
    """Return a copy of ``geom_model`` with every cylinder + end-spheres triple as one capsule.

    A cylinder of radius r and length ℓ whose two end-cap centres carry spheres of radius r on
    the same joint becomes ``coal.Capsule(r, ℓ)`` (Coal takes the *full* length). Spheres so
    absorbed are dropped; everything else is kept as it is.
    """
    out = pin.GeometryModel()
    objs = list(geom_model.geometryObjects)
    absorbed: set[int] = set()
    capsule_of: dict[int, coal.Capsule] = {}
    for i, go in enumerate(objs):
        g = go.geometry
        if not isinstance(g, coal.Cylinder):
            continue
        a, b, r = segment_of(g, go.placement)  # type: ignore[misc]
        ends = []
        for k, other in enumerate(objs):
            og = other.geometry
            if k == i or other.parentJoint != go.parentJoint or not isinstance(og, coal.Sphere):
                continue
            if abs(og.radius - r) > tol:
                continue
            c = other.placement.translation
            if min(np.linalg.norm(c - a), np.linalg.norm(c - b)) < tol:
                ends.append(k)
        if len(ends) >= 2:
            absorbed.update(ends)
            capsule_of[i] = coal.Capsule(r, 2.0 * g.halfLength)
    for i, go in enumerate(objs):
        if i in absorbed:
            continue
        geometry = capsule_of.get(i, go.geometry)
        new = pin.GeometryObject(go.name, go.parentJoint, go.parentFrame, go.placement, geometry)
        new.meshColor = go.meshColor
        out.addGeometryObject(new)
    return out
