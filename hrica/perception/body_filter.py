r"""Robot body removal (paper §V-B, steps 1–6) and the influence crop.

The robot body is covered by geometric elements built at the configuration of the frame's
capture time. Three methods:

* ``"spheres"`` — the paper's: along each link (segment J_i–J_{i+1} of length ℓ and radius r
  from the robot's collision capsules), the λ + 1 sphere centres of
  :func:`~hrica.perception.link_spheres` with r_s² = (d/2)² + r², d = ℓ/λ (steps 3–5).
* ``"capsules"`` / ``"cylinders"`` — the paper's alternatives: one capsule (or flat-ended
  cylinder) of radius r per link segment.
* ``"exact"`` — the robot's own Coal collision geometry in its own frames (``coal.Capsule``,
  ``coal.Cylinder``, ``coal.Sphere``, ``coal.Box``, ``coal.Ellipsoid``), evaluated
  analytically. For the DIA10, whose collision model *is* joint-to-joint capsules, it
  coincides with ``"capsules"`` up to round-off.

Every element e has a core (a point, a segment or a shape) and a radius ρ_e, and a point's
*clearance* is c(p) = min_e (‖p − core_e‖ − ρ_e) (for ``"exact"``: the distance to the shape
surface, negative inside, or for boxes/ellipsoids a conservative bound). The filter
removes the points with c(p) ≤ ``margin`` (the elements padded by the margin, to absorb
depth noise and calibration errors) and the influence crop keeps only points with
c(p) ≤ η_lim (the elements "increased until [they reach] the range of influence").

Step 6, η' = η − r_s: :attr:`BodyElements.offsets` is the radius to subtract from a distance
measured to each element's core (r_s + margin for spheres, r + margin for capsules; the
margin alone for ``"exact"``, whose distances are to the surface already).
"""

from __future__ import annotations

from typing import NamedTuple

import coal
import numpy as np
from numpy.typing import NDArray

from .._validation import positive
from ..exceptions import InvalidParameterError
from ..robots.robot import Robot
from ..state import RobotState
from .spheres import link_spheres

__all__ = ["FILTER_METHODS", "BodyElements", "BodyFilter"]

#: The robot-removal methods.
FILTER_METHODS = ("spheres", "capsules", "cylinders", "exact")


class BodyElements(NamedTuple):
    """The geometric elements covering the robot at one configuration.

    Attributes:
        method: One of :data:`FILTER_METHODS`.
        a: Core start per element, shape (m, 3) [m] (the centre for spheres).
        b: Core end per element, shape (m, 3) [m] (equal to ``a`` for spheres).
        radius: Element radius ρ_e without the margin, shape (m,) [m].
        link: Index of the robot capsule (link) each element covers, shape (m,).
        offsets: Radius step 6 subtracts from distances to each element's core, shape (m,)
            [m] (ρ_e + margin; the margin alone for ``"exact"``).
    """

    method: str
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    radius: NDArray[np.float64]
    link: NDArray[np.int64]
    offsets: NDArray[np.float64]


def _row_norms(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """‖x_i‖ of each row of an (N, 3) array (column-wise: faster than einsum here)."""
    return np.sqrt(x[:, 0] * x[:, 0] + x[:, 1] * x[:, 1] + x[:, 2] * x[:, 2])


def _segment_distance(
    p: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distance from each point (N, 3) to the segment a–b, shape (N,)."""
    ba = b - a
    baba = float(ba @ ba)
    pa = p - a
    if baba < 1e-16:
        return _row_norms(pa)
    s = pa @ (ba / baba)
    np.clip(s, 0.0, 1.0, out=s)
    pa -= s[:, None] * ba
    return _row_norms(pa)


class BodyFilter:
    """Remove the robot from a cloud and crop it to the range of influence.

    Args:
        robot: The robot; its collision capsules define the links.
        method: One of :data:`FILTER_METHODS`.
        margin: Padding of the elements [m] (≥ 0).
        lam: λ, spheres per link interval, for ``"spheres"`` (positive integer).

    Raises:
        InvalidParameterError: unknown method, negative margin, bad λ; for ``"exact"`` a
            collision shape that is not a capsule, cylinder, sphere, box or ellipsoid.
    """

    def __init__(
        self, robot: Robot, method: str = "spheres", margin: float = 0.03, lam: int = 4
    ) -> None:
        if method not in FILTER_METHODS:
            raise InvalidParameterError(
                f"unknown body filter {method!r}; valid: {', '.join(FILTER_METHODS)}"
            )
        if isinstance(lam, bool) or int(lam) != lam or lam < 1:
            raise InvalidParameterError(f"lam (λ) must be a positive integer, got {lam!r}")
        self.robot = robot
        self.method = method
        self.margin = positive(margin, "margin", allow_zero=True)
        self.lam = int(lam)
        self.state = RobotState(robot)
        self._shapes = []
        self._cache: tuple[NDArray[np.float64], BodyElements] | None = None
        if method == "exact":
            ok = (coal.Capsule, coal.Cylinder, coal.Sphere, coal.Box, coal.Ellipsoid)
            for go in robot.collision_model.geometryObjects:
                if not isinstance(go.geometry, ok):
                    raise InvalidParameterError(
                        f"exact body filter: geometry {go.name!r} is a "
                        f"{type(go.geometry).__name__}; supported: capsule, cylinder, sphere, "
                        "box, ellipsoid"
                    )
                self._shapes.append(go.geometry)

    # ----------------------------------------------------------------- elements
    def elements(self, q: NDArray[np.float64]) -> BodyElements:
        """The elements at configuration θ = ``q`` (the last result is reused for the same q)."""
        qv = np.asarray(q, dtype=np.float64)
        if self._cache is not None and np.array_equal(self._cache[0], qv):
            return self._cache[1]
        el = self._elements(qv)
        self._cache = (qv.copy(), el)
        return el

    def _elements(self, q: NDArray[np.float64]) -> BodyElements:
        self.state.update(q)
        caps = self.state.capsules()
        A, B, R, L = [], [], [], []
        for i, c in enumerate(caps):
            if self.method == "spheres":
                if c.length == 0.0:
                    A.append(c.a[None]), B.append(c.a[None]), R.append([c.radius]), L.append([i])
                    continue
                ls = link_spheres(c.a, c.b, c.radius, self.lam)
                n = len(ls.centres)
                A.append(ls.centres), B.append(ls.centres)
                R.append(np.full(n, ls.radius)), L.append(np.full(n, i))
            else:
                A.append(c.a[None]), B.append(c.b[None]), R.append([c.radius]), L.append([i])
        a = np.concatenate(A) if A else np.zeros((0, 3))
        b = np.concatenate(B) if B else np.zeros((0, 3))
        r = np.concatenate([np.asarray(x, float) for x in R]) if R else np.zeros(0)
        link = np.concatenate([np.asarray(x, np.int64) for x in L]) if L else np.zeros(0, int)
        off = np.full(len(r), self.margin) if self.method == "exact" else r + self.margin
        return BodyElements(self.method, a, b, r, link, off)

    # ---------------------------------------------------------------- clearance
    def clearance(self, points: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
        """c(p): distance from each point to the robot's elements, negative inside, (N,) [m]."""
        pts = np.asarray(points, dtype=np.float64)
        out = np.full(len(pts), np.inf)
        if len(pts) == 0:
            return out
        if self.method == "exact":
            self.state.update(q)
            for k, shape in enumerate(self._shapes):
                M = self.state.geometry_placement(k)
                local = (pts - M.translation) @ M.rotation
                np.minimum(out, _shape_clearance(shape, local), out=out)
            return out
        el = self.elements(q)
        if self.method == "spheres":
            # ‖p − c‖² = ‖p‖² − 2 p·c + ‖c‖² for all pairs at once, shape (N, m)
            p2 = _row_norms(pts) ** 2
            c2 = _row_norms(el.a) ** 2
            d2 = np.maximum(p2[:, None] - 2.0 * pts @ el.a.T + c2[None, :], 0.0)
            return np.min(np.sqrt(d2) - el.radius[None, :], axis=1)
        for a, b, r in zip(el.a, el.b, el.radius, strict=True):
            if self.method == "capsules":
                d = _segment_distance(pts, a, b) - r
            else:
                d = _cylinder_clearance(pts, a, b, r)
            np.minimum(out, d, out=out)
        return out

    def classify(
        self,
        points: NDArray[np.float64],
        q: NDArray[np.float64],
        eta_lim: float,
        groups: NDArray[np.int64] | None = None,
    ) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
        """Robot points (c ≤ margin) and points in the range of influence (margin < c ≤ η_lim).

        With ``groups`` (a group id per point, e.g. its image tile, so that a group is a
        small patch of surface), whole groups are decided at once when possible: c is
        1-Lipschitz, so with the group's centroid g and radius R = max ‖p − g‖ every point of
        the group has c(p) ∈ [c(g) − R, c(g) + R]. Only groups whose interval straddles the
        margin or η_lim are evaluated point by point. The result is the same as without
        groups (up to round-off exactly at a threshold).

        Returns:
            ``(robot, near)``, two masks of shape (N,).
        """
        pts = np.asarray(points, dtype=np.float64)
        n = len(pts)
        if groups is None or n == 0 or not self.lipschitz:
            c = self.clearance(pts, q)
            robot = c <= self.margin
            return robot, ~robot & (c <= eta_lim)
        order = np.argsort(groups, kind="stable")
        gs = groups[order]
        starts = np.concatenate([[0], np.flatnonzero(gs[1:] != gs[:-1]) + 1])
        counts = np.diff(np.append(starts, n))
        ps = np.take(pts, order, axis=0)
        centre = np.add.reduceat(ps, starts, axis=0) / counts[:, None]
        own = np.repeat(np.arange(len(starts)), counts)
        dev = ps - np.take(centre, own, axis=0)
        dev *= dev
        rad = np.sqrt(np.maximum.reduceat(dev.sum(axis=1), starts))
        cg = self.clearance(centre, q)
        lo, hi = cg - rad, cg + rad
        g_robot = hi <= self.margin
        g_near = (lo > self.margin) & (hi <= eta_lim)
        g_exact = ~(g_robot | g_near | (lo > eta_lim))
        robot_s = g_robot[own]
        near_s = g_near[own]
        ex = np.flatnonzero(g_exact[own])
        if len(ex):
            c = self.clearance(np.take(ps, ex, axis=0), q)
            r_ex = c <= self.margin
            robot_s[ex] = r_ex
            near_s[ex] = ~r_ex & (c <= eta_lim)
        robot = np.empty(n, dtype=bool)
        near = np.empty(n, dtype=bool)
        robot[order] = robot_s
        near[order] = near_s
        return robot, near

    @property
    def lipschitz(self) -> bool:
        """True when the clearance is 1-Lipschitz (all methods but ellipsoids in ``exact``)."""
        return not any(isinstance(s, coal.Ellipsoid) for s in self._shapes)

    def robot_mask(self, points: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.bool_]:
        """True for the points inside the padded elements (the robot's own points)."""
        return self.clearance(points, q) <= self.margin


def _cylinder_clearance(p, a, b, r):
    """Distance to a solid flat-ended cylinder (segment a–b, radius r), negative inside."""
    ba = b - a
    L = float(np.linalg.norm(ba))
    if L < 1e-12:
        return np.linalg.norm(p - a, axis=1) - r
    u = ba / L
    s = (p - a) @ u
    radial = np.linalg.norm((p - a) - s[:, None] * u, axis=1) - r
    axial = np.abs(s - L / 2) - L / 2
    outside = np.sqrt(np.maximum(radial, 0) ** 2 + np.maximum(axial, 0) ** 2)
    return outside + np.minimum(np.maximum(radial, axial), 0.0)


def _shape_clearance(shape: coal.CollisionGeometry, local: NDArray[np.float64]):
    """Signed distance of points (in the shape's frame) to a Coal primitive's surface.

    Exact for capsules, cylinders, spheres and boxes. For ellipsoids it is the distance to the
    sphere of the smallest semi-axis scaled out, a bound that is exact on the axes: the
    point is inside iff the value is ≤ 0.
    """
    if isinstance(shape, coal.Capsule):
        h = shape.halfLength
        z = np.clip(local[:, 2], -h, h)
        d = local.copy()
        d[:, 2] -= z
        return np.linalg.norm(d, axis=1) - shape.radius
    if isinstance(shape, coal.Sphere):
        return np.linalg.norm(local, axis=1) - shape.radius
    if isinstance(shape, coal.Cylinder):
        h = shape.halfLength
        radial = np.hypot(local[:, 0], local[:, 1]) - shape.radius
        axial = np.abs(local[:, 2]) - h
        outside = np.sqrt(np.maximum(radial, 0) ** 2 + np.maximum(axial, 0) ** 2)
        return outside + np.minimum(np.maximum(radial, axial), 0.0)
    if isinstance(shape, coal.Box):
        q = np.abs(local) - np.asarray(shape.halfSide)
        outside = np.linalg.norm(np.maximum(q, 0.0), axis=1)
        return outside + np.minimum(q.max(axis=1), 0.0)
    if isinstance(shape, coal.Ellipsoid):
        radii = np.asarray(shape.radii)
        k = np.linalg.norm(local / radii, axis=1)
        return (k - 1.0) * radii.min()
    raise InvalidParameterError(f"unsupported shape {type(shape).__name__}")
