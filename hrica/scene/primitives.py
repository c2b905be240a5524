r"""Scene primitives and their vectorised ray intersections.

Every primitive answers :meth:`first_hit`: for rays ``o + t·d`` from one origin ``o`` (the
camera centre) with directions ``d`` (M, 3) — *not* normalised — the smallest ``t > 0`` at
which the ray enters the primitive, ``inf`` for a miss. With the camera's rays
``d = R_rd (x_n, y_n, 1)`` the parameter ``t`` is the depth z_d itself (eq 23). The origin
must be outside every closed primitive (a camera inside a body sees nothing sensible).

The capsule is the union of the cylinder of radius r around the segment a–b and two spheres
of radius r at a and b, so its first hit is the minimum of the three first hits. The
cylinder body is the quadric ‖(p − a) − ((p − a)·u) u‖² = r² with u = (b − a)/ℓ, limited
to 0 < (p − a)·(b − a) < ℓ².
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._validation import as_vector, positive
from ..exceptions import InvalidParameterError
from .labels import ENVIRONMENT, HUMAN, LABEL_NAMES, ROBOT

__all__ = ["Box", "Plane", "Primitive", "SceneCapsule"]

_EPS = 1e-12


def _check_label(label: int) -> int:
    if label not in LABEL_NAMES:
        raise InvalidParameterError(f"label must be one of {LABEL_NAMES}, got {label!r}")
    return int(label)


def _sphere_hit(
    oc: NDArray[np.float64], d_oc: NDArray[np.float64], dd: NDArray[np.float64], r: float
) -> NDArray[np.float64]:
    """Entry t of rays into the sphere ‖o + t d − c‖ = r; ``oc = o − c``, ``d_oc = d·oc``."""
    c = float(oc @ oc) - r * r
    disc = d_oc * d_oc - dd * c
    t = np.full(d_oc.shape, np.inf)
    ok = disc >= 0
    t[ok] = (-d_oc[ok] - np.sqrt(disc[ok])) / dd[ok]
    t[t <= 0] = np.inf
    return t


class Primitive:
    """Base of the scene primitives: a name and a ground-truth label."""

    name: str
    label: int

    def first_hit(
        self, origin: NDArray[np.float64], dirs: NDArray[np.float64], dd: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Smallest t > 0 of each ray's entry, shape (M,); ``dd`` is ‖d‖² per ray."""
        raise NotImplementedError

    def normals(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Outward unit normals at surface points, shape (M, 3)."""
        raise NotImplementedError

    def aabb(self) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
        """Axis-aligned bounds (lo, hi) [m], or ``None`` when unbounded."""
        return None


@dataclass(frozen=True, eq=False)
class SceneCapsule(Primitive):
    """A capsule: the points within ``radius`` of the segment a–b (a sphere when a = b).

    Attributes:
        a: Segment start, shape (3,) [m].
        b: Segment end, shape (3,) [m].
        radius: Radius r [m].
        name: Name for reports (the robot's geometry or the human's segment name).
        label: Ground-truth label of its pixels (:data:`~hrica.scene.labels.ROBOT`, ...).
    """

    a: NDArray[np.float64]
    b: NDArray[np.float64]
    radius: float
    name: str = "capsule"
    label: int = ENVIRONMENT

    def __post_init__(self) -> None:
        object.__setattr__(self, "a", as_vector(self.a, 3, "a", InvalidParameterError))
        object.__setattr__(self, "b", as_vector(self.b, 3, "b", InvalidParameterError))
        object.__setattr__(self, "radius", positive(self.radius, "radius"))
        object.__setattr__(self, "label", _check_label(self.label))

    @classmethod
    def robot(cls, a: ArrayLike, b: ArrayLike, radius: float, name: str) -> SceneCapsule:
        """A robot capsule (label ROBOT)."""
        return cls(np.asarray(a), np.asarray(b), radius, name, ROBOT)

    @classmethod
    def human(cls, a: ArrayLike, b: ArrayLike, radius: float, name: str) -> SceneCapsule:
        """A human body capsule (label HUMAN)."""
        return cls(np.asarray(a), np.asarray(b), radius, name, HUMAN)

    def first_hit(self, origin, dirs, dd):
        r = self.radius
        oa = origin - self.a
        d_oa = dirs @ oa
        t = _sphere_hit(oa, d_oa, dd, r)
        ba = self.b - self.a
        baba = float(ba @ ba)
        if baba < _EPS:
            return t
        d_ba = dirs @ ba
        t = np.minimum(t, _sphere_hit(oa - ba, d_oa - d_ba, dd, r))
        baoa = float(ba @ oa)
        A = baba * dd - d_ba * d_ba
        B = baba * d_oa - baoa * d_ba
        C = baba * float(oa @ oa) - baoa * baoa - r * r * baba
        disc = B * B - A * C
        ok = (disc >= 0) & (A > _EPS)
        tc = np.full(dirs.shape[0], np.inf)
        tc[ok] = (-B[ok] - np.sqrt(disc[ok])) / A[ok]
        y = baoa + tc * d_ba
        body = (tc > 0) & (y > 0) & (y < baba)
        return np.where(body, np.minimum(t, tc), t)

    def normals(self, points):
        ba = self.b - self.a
        baba = float(ba @ ba)
        s = np.zeros(len(points)) if baba < _EPS else np.clip((points - self.a) @ ba / baba, 0, 1)
        n = points - (self.a + s[:, None] * ba)
        return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), _EPS)

    def aabb(self):
        return np.minimum(self.a, self.b) - self.radius, np.maximum(self.a, self.b) + self.radius


@dataclass(frozen=True, eq=False)
class Box(Primitive):
    """An oriented box.

    Attributes:
        placement: Pose of the box centre in the base frame.
        half_extents: Half side lengths along the box axes, shape (3,) [m].
        name: Name for reports.
        label: Ground-truth label of its pixels.
    """

    placement: pin.SE3
    half_extents: NDArray[np.float64]
    name: str = "box"
    label: int = ENVIRONMENT

    def __post_init__(self) -> None:
        h = as_vector(self.half_extents, 3, "half_extents", InvalidParameterError)
        if np.any(h <= 0):
            raise InvalidParameterError(f"half_extents must be > 0, got {h.tolist()}")
        object.__setattr__(self, "half_extents", h)
        object.__setattr__(self, "placement", pin.SE3(self.placement))
        object.__setattr__(self, "label", _check_label(self.label))

    @classmethod
    def from_bounds(cls, lo: ArrayLike, hi: ArrayLike, name: str = "box", label: int = ENVIRONMENT):
        """An axis-aligned box between the corners ``lo`` and ``hi`` [m]."""
        lo_, hi_ = np.asarray(lo, float), np.asarray(hi, float)
        return cls(pin.SE3(np.eye(3), (lo_ + hi_) / 2), (hi_ - lo_) / 2, name, label)

    def first_hit(self, origin, dirs, dd):
        R, c, h = self.placement.rotation, self.placement.translation, self.half_extents
        o = R.T @ (origin - c)
        d = dirs @ R
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d
            t1 = (-h - o) * inv
            t2 = (h - o) * inv
        tmin = np.nanmax(np.minimum(t1, t2), axis=1)
        tmax = np.nanmin(np.maximum(t1, t2), axis=1)
        hit = (tmax >= tmin) & (tmin > 0)
        return np.where(hit, tmin, np.inf)

    def normals(self, points):
        R, c, h = self.placement.rotation, self.placement.translation, self.half_extents
        local = (points - c) @ R
        k = np.argmax(np.abs(local) / h, axis=1)
        n = np.zeros_like(local)
        n[np.arange(len(local)), k] = np.sign(local[np.arange(len(local)), k])
        return n @ R.T

    def aabb(self):
        ext = np.abs(self.placement.rotation) @ self.half_extents
        c = self.placement.translation
        return c - ext, c + ext


@dataclass(frozen=True, eq=False)
class Plane(Primitive):
    """An infinite plane n·p = offset, seen from both sides (floor, walls).

    Attributes:
        normal: Unit normal n, shape (3,).
        offset: Plane offset [m].
        name: Name for reports.
        label: Ground-truth label of its pixels.
    """

    normal: NDArray[np.float64] = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    offset: float = 0.0
    name: str = "floor"
    label: int = ENVIRONMENT

    def __post_init__(self) -> None:
        n = as_vector(self.normal, 3, "normal", InvalidParameterError)
        nn = np.linalg.norm(n)
        if nn < 1e-9:
            raise InvalidParameterError("plane normal must be non-zero")
        object.__setattr__(self, "normal", n / nn)
        object.__setattr__(self, "offset", float(self.offset))
        object.__setattr__(self, "label", _check_label(self.label))

    def first_hit(self, origin, dirs, dd):
        dn = dirs @ self.normal
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (self.offset - float(origin @ self.normal)) / dn
        return np.where(np.isfinite(t) & (t > 0), t, np.inf)

    def normals(self, points):
        return np.broadcast_to(self.normal, points.shape).copy()
