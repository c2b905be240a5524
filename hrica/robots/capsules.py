"""Collision capsules: the geometry hrica measures distances with.

URDF has no capsule primitive, so capsules are written as a cylinder plus two end spheres
(our DIA10, Franka's ``panda_collision.urdf``). :func:`capsulize` merges each such triple
into one ``coal.Capsule``; spheres that are not the end of a cylinder stay spheres.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

__all__ = ["Capsule", "CapsuleFit", "capsulize", "mesh_to_capsules", "segment_of"]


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


class CapsuleFit(NamedTuple):
    """How well the capsule fitted to one collision mesh encloses it.

    Attributes:
        name: Name of the geometry object.
        radius: Capsule radius r [m].
        length: Segment length ℓ [m] (Coal's full length; the capsule spans ℓ + 2r).
        volume: Capsule volume π r² ℓ + 4/3 π r³ [m³].
        hull_volume: Volume of the mesh's convex hull [m³] (0 for a flat mesh).
        vertices: Number of mesh vertices.
    """

    name: str
    radius: float
    length: float
    volume: float
    hull_volume: float
    vertices: int

    @property
    def volume_ratio(self) -> float:
        """Capsule volume over hull volume (≥ 1; ``inf`` for a flat mesh)."""
        return self.volume / self.hull_volume if self.hull_volume > 0 else float("inf")


def _hull_volume(v: NDArray[np.float64]) -> float:
    from scipy.spatial import ConvexHull, QhullError

    try:
        return float(ConvexHull(v).volume)
    except (QhullError, ValueError):  # flat or degenerate mesh
        return 0.0


def mesh_to_capsules(
    geom: pin.GeometryModel,
) -> tuple[pin.GeometryModel, tuple[CapsuleFit, ...]]:
    """Replace each mesh by the capsule that encloses its vertices; keep primitives as they are.

    The axis is the vertices' first principal direction (PCA about their mean c); the radius
    r is the largest distance of a vertex from that axis; the segment [t_lo, t_hi] along it
    is shrunk as far as the end spheres still cover the extreme vertices
    (t_hi = max_i(t_i − √(r² − ρ_i²)), t_lo = min_i(t_i + √(r² − ρ_i²)), with t_i the axial
    and ρ_i the radial coordinate of vertex i). Every vertex is inside the capsule.

    Returns:
        The new geometry model and one :class:`CapsuleFit` per replaced mesh.
    """
    out = pin.GeometryModel()
    fits = []
    for go in geom.geometryObjects:
        g = go.geometry
        if isinstance(g, coal.BVHModelBase):
            v = np.asarray(g.vertices(), dtype=float)
            if len(v) < 2:
                continue
            c = v.mean(axis=0)
            _, _, vt = np.linalg.svd(v - c, full_matrices=False)
            axis = vt[0]
            t = (v - c) @ axis
            radial = np.linalg.norm((v - c) - np.outer(t, axis), axis=1)
            r = float(radial.max())
            # shrink the segment so that its end spheres still cover the extreme vertices
            cap = np.sqrt(np.maximum(r**2 - radial**2, 0.0))  # half-chord of each vertex
            t_hi = float(np.max(t - cap))
            t_lo = float(np.min(t + cap))
            if t_hi < t_lo:
                t_hi = t_lo = 0.5 * (t_hi + t_lo)
            mid = c + 0.5 * (t_hi + t_lo) * axis
            length = max(t_hi - t_lo, 1e-6)
            z = np.array([0.0, 0.0, 1.0])
            rot = pin.Quaternion.FromTwoVectors(z, axis).matrix()
            local = pin.SE3(rot, mid)
            new = pin.GeometryObject(
                go.name, go.parentJoint, go.parentFrame, go.placement * local,
                coal.Capsule(r, length),
            )  # fmt: skip
            out.addGeometryObject(new)
            volume = float(np.pi * r**2 * length + 4.0 / 3.0 * np.pi * r**3)
            fits.append(CapsuleFit(go.name, r, length, volume, _hull_volume(v), len(v)))
        else:
            out.addGeometryObject(go.copy())
    return out, tuple(fits)
