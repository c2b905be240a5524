r"""Robot body removal (paper §V-B, steps 1–6) and the influence crop.

The robot body is covered by geometric elements built at the configuration of the frame's
capture time. Three methods:

* ``"spheres"`` — the paper's: along each link (segment J_i–J_{i+1} of length ℓ and radius r
  from the robot's collision capsules), the λ + 1 sphere centres of
  :func:`~hrica.perception.link_spheres` with r_s² = (d/2)² + r², d = ℓ/λ (steps 3–5).
* ``"capsules"`` / ``"cylinders"`` — the paper's alternatives: one capsule of radius r per
  link segment, or one flat-ended cylinder of radius r that encloses it (the segment extended
  by r at both ends, so that the joint ends are covered too: the paper asks for elements that
  "completely enclose the links and joints"; it reaches beyond the capsule by at most
  r(√2 − 1) at the rims).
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

from .. import fast
from .._validation import positive
from ..exceptions import InvalidParameterError
from ..robots.robot import Robot
from ..state import RobotState
from . import _kernels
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


def _segments(a: NDArray[np.float64], b: NDArray[np.float64]):
    """Segment starts, directions u = b − a and 1/‖u‖² (0 for points), for the kernels."""
    a = np.ascontiguousarray(a, dtype=np.float64)
    u = np.ascontiguousarray(b - a, dtype=np.float64)
    uu = np.einsum("ij,ij->i", u, u)
    inv = np.where(uu > 1e-16, 1.0 / np.where(uu > 1e-16, uu, 1.0), 0.0)
    return a, u, inv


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
        self._el: BodyElements | None = None
        self._units: tuple | None = None
        self._links: list = []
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
            elif self.method == "cylinders":  # the enclosing cylinder: the axis grown by r
                ab = c.b - c.a
                u = ab / c.length if c.length > 0.0 else np.array([0.0, 0.0, 1.0])
                A.append((c.a - c.radius * u)[None]), B.append((c.b + c.radius * u)[None])
                R.append([c.radius]), L.append([i])
            else:
                A.append(c.a[None]), B.append(c.b[None]), R.append([c.radius]), L.append([i])
        a = np.concatenate(A) if A else np.zeros((0, 3))
        b = np.concatenate(B) if B else np.zeros((0, 3))
        r = np.concatenate([np.asarray(x, float) for x in R]) if R else np.zeros(0)
        link = np.concatenate([np.asarray(x, np.int64) for x in L]) if L else np.zeros(0, int)
        off = np.full(len(r), self.margin) if self.method == "exact" else r + self.margin
        return BodyElements(self.method, a, b, r, link, off)

    # ---------------------------------------------------------------- clearance
    def _prepare(self, q: NDArray[np.float64]) -> int:
        """Set up the elements at q; return the number m of culling units.

        The units are the elements themselves, except for ``"spheres"``, where they are the
        links (each with its λ + 1 spheres).
        """
        if self.method == "exact":
            self.state.update(q)
            return len(self._shapes)
        self._el = el = self.elements(q)
        if self.method == "spheres":
            self.state.update(q)
            caps = self.state.capsules()
            self._links = []
            for i, c in enumerate(caps):
                mine = el.link == i
                self._links.append((c.a, c.b, c.radius, float(el.radius[mine][0]), el.a[mine]))
            return len(self._links)
        return len(el.radius)

    def _element_clearance(
        self, e: int, pts: NDArray[np.float64], thresholds: tuple[float, ...] = ()
    ) -> NDArray[np.float64]:
        """Clearance of points to unit ``e`` alone (after :meth:`_prepare`), shape (N,).

        For the spheres of a link with ``thresholds`` t ≥ 0, the value v is only *faithful*:
        (v ≤ t) ⟺ (c ≤ t) for each t, which is all the classification needs, and it is
        cheaper: the spheres lie between the link's capsules of radius r and r_s, so with the
        segment distance s, c ∈ [s − r_s, s − r] (for c > 0) and only points whose interval
        contains a threshold are measured sphere by sphere.
        """
        if self.method == "exact":
            M = self.state.geometry_placement(e)
            local = (pts - M.translation) @ M.rotation
            return _shape_clearance(self._shapes[e], local)
        el = self._el
        if self.method == "spheres":
            a, b, r, rs, centres = self._links[e]
            if not thresholds:
                return _spheres_clearance(pts, centres, rs)
            seg = _segment_distance(pts, a, b)
            v = seg - rs
            need = np.zeros(len(pts), dtype=bool)
            for t in thresholds:
                need |= (v <= t) & (seg - r > t)
            idx = np.flatnonzero(need)
            if len(idx):
                v[idx] = _spheres_clearance(np.take(pts, idx, axis=0), centres, rs)
            return v
        if self.method == "capsules":
            return _segment_distance(pts, el.a[e], el.b[e]) - el.radius[e]
        return _cylinder_clearance(pts, el.a[e], el.b[e], el.radius[e])

    def element_clearances(
        self, points: NDArray[np.float64], q: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """Clearance of each point to each element, shape (N, m) [m]."""
        pts = np.asarray(points, dtype=np.float64)
        m = self._prepare(q)
        out = np.empty((len(pts), m))
        for e in range(m):
            out[:, e] = self._element_clearance(e, pts)
        return out

    def clearance(self, points: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.float64]:
        """c(p) = min_e c_e(p): distance to the robot's elements, negative inside, (N,) [m]."""
        pts = np.asarray(points, dtype=np.float64)
        out = np.full(len(pts), np.inf)
        if len(pts) == 0:
            return out
        if self.method == "spheres":
            el = self.elements(q)
            return _spheres_clearance(pts, el.a, el.radius)
        m = self._prepare(q)
        for e in range(m):
            np.minimum(out, self._element_clearance(e, pts), out=out)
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
        small patch of surface) the work is culled per group. Each c_e is 1-Lipschitz, so with
        the group's centroid g and radius R = max ‖p − g‖ every point of the group has
        c_e(p) ∈ [c_e(g) − R, c_e(g) + R]. A group is decided at once when its interval for
        c = min_e c_e lies on one side of the margin and of η_lim; otherwise its points are
        evaluated only against the elements that can change the answer: those with
        c_e(g) − R ≤ margin when c(g) + R ≤ η_lim already (only "robot or not" is open),
        else those with c_e(g) − R ≤ η_lim. The result is the same as without groups (up
        to round-off exactly at a threshold).

        Returns:
            ``(robot, near)``, two masks of shape (N,).
        """
        pts = np.asarray(points, dtype=np.float64)
        n = len(pts)
        margin = self.margin
        if n and fast.enabled():
            out = self._classify_compiled(pts, q, eta_lim)
            if out is not None:
                return out
        if groups is None or n == 0 or not self.lipschitz:
            c = self.clearance(pts, q)
            robot = c <= margin
            return robot, ~robot & (c <= eta_lim)
        order = np.argsort(groups, kind="stable")
        gs = groups[order]
        starts = np.concatenate([[0], np.flatnonzero(gs[1:] != gs[:-1]) + 1])
        counts = np.diff(np.append(starts, n))
        ps = np.take(pts, order, axis=0)
        centre = np.add.reduceat(ps, starts, axis=0) / counts[:, None]
        own = np.repeat(np.arange(len(starts)), counts)
        rad = np.sqrt(np.maximum.reduceat(_row_norms(ps - np.take(centre, own, axis=0)) ** 2,
                                          starts))  # fmt: skip
        ce = self.element_clearances(centre, q)  # (G, m), also prepares the elements
        cg = _min_columns(ce)
        lo, hi = cg - rad, cg + rad
        g_robot = hi <= margin
        g_near = (lo > margin) & (hi <= eta_lim)
        g_exact = ~(g_robot | g_near | (lo > eta_lim))
        robot_s = g_robot[own]
        near_s = g_near[own]
        ex_groups = np.flatnonzero(g_exact)
        if len(ex_groups):
            inside_eta = hi[ex_groups] <= eta_lim  # every point is within η_lim already
            thr = np.where(inside_eta, margin, eta_lim)
            relevant = (ce[ex_groups] - rad[ex_groups, None]) <= thr[:, None]
            cmin = np.full(n, np.inf)
            for e in range(ce.shape[1]):
                gsel = ex_groups[relevant[:, e]]
                if len(gsel) == 0:
                    continue
                lens = counts[gsel]
                idx = np.repeat(starts[gsel] - np.cumsum(lens) + lens, lens) + np.arange(lens.sum())
                c = self._element_clearance(e, np.take(ps, idx, axis=0), (margin, eta_lim))
                cmin[idx] = np.minimum(cmin[idx], c)
            lens = counts[ex_groups]
            idx = np.repeat(starts[ex_groups] - np.cumsum(lens) + lens, lens) + np.arange(
                lens.sum()
            )
            always_near = np.repeat(inside_eta, lens)
            c = cmin[idx]
            r_ex = c <= margin
            robot_s[idx] = r_ex
            near_s[idx] = ~r_ex & (always_near | (c <= eta_lim))
        robot = np.empty(n, dtype=bool)
        near = np.empty(n, dtype=bool)
        robot[order] = robot_s
        near[order] = near_s
        return robot, near

    @property
    def compiled(self) -> bool:
        """True when :meth:`classify` runs the compiled kernel (Numba on; spheres, capsules,
        or ``"exact"`` with capsule and sphere shapes only); it then ignores ``groups``."""
        if not fast.enabled():
            return False
        if self.method in ("spheres", "capsules"):
            return True
        return self.method == "exact" and all(
            isinstance(s, (coal.Capsule, coal.Sphere)) for s in self._shapes
        )

    def _classify_compiled(self, pts, q, eta_lim):
        """The compiled loop (:func:`~hrica.perception._kernels.classify_units`), or None."""
        if not self.compiled:
            return None
        pts = np.ascontiguousarray(pts)
        qv = np.asarray(q, dtype=np.float64)
        if self._units is None or not np.array_equal(self._units[0], qv):
            self._units = (qv.copy(), self._kernel_units(qv))
        return _kernels.classify_units(pts, *self._units[1], self.margin, float(eta_lim))

    def _kernel_units(self, q):
        """The units of :func:`~hrica.perception._kernels.classify_units` at q."""
        no_spheres = np.zeros((0, 3)), np.zeros(0)
        if self.method == "spheres":
            el = self.elements(q)
            self.state.update(q)
            caps = self.state.capsules()
            order = np.argsort(el.link, kind="stable")
            counts = np.bincount(el.link, minlength=len(caps))
            first = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
            la, lu, linv = _segments(np.array([c.a for c in caps]), np.array([c.b for c in caps]))
            lr = np.array([c.radius for c in caps], dtype=np.float64)
            lrs = np.array([el.radius[el.link == i].max() if counts[i] else 0.0
                            for i in range(len(caps))])  # fmt: skip
            centres, radius = np.ascontiguousarray(el.a[order]), el.radius[order]
        elif self.method == "capsules":
            el = self.elements(q)
            la, lu, linv = _segments(el.a, el.b)
            lr = lrs = np.ascontiguousarray(el.radius, dtype=np.float64)
            first = np.zeros(len(lr) + 1, dtype=np.int64)
            centres, radius = no_spheres
        else:  # exact, capsules and spheres only
            self.state.update(q)
            A, B, r = [], [], []
            for k, shape in enumerate(self._shapes):
                M = self.state.geometry_placement(k)
                h = shape.halfLength if isinstance(shape, coal.Capsule) else 0.0
                axis = M.rotation[:, 2]
                A.append(M.translation - h * axis)
                B.append(M.translation + h * axis)
                r.append(shape.radius)
            la, lu, linv = _segments(np.array(A).reshape(-1, 3), np.array(B).reshape(-1, 3))
            lr = lrs = np.array(r, dtype=np.float64)
            first = np.zeros(len(lr) + 1, dtype=np.int64)
            centres, radius = no_spheres
        return la, lu, linv, lr, lrs, centres, radius, first

    @property
    def lipschitz(self) -> bool:
        """True when the clearance is 1-Lipschitz (all methods but ellipsoids in ``exact``)."""
        return not any(isinstance(s, coal.Ellipsoid) for s in self._shapes)

    def robot_mask(self, points: NDArray[np.float64], q: NDArray[np.float64]) -> NDArray[np.bool_]:
        """True for the points inside the padded elements (the robot's own points)."""
        return self.clearance(points, q) <= self.margin


def _spheres_clearance(
    pts: NDArray[np.float64], centres: NDArray[np.float64], radius: float | NDArray[np.float64]
) -> NDArray[np.float64]:
    """min_j (‖p − c_j‖ − r_j) for all points at once, shape (N,)."""
    # ‖p − c‖² = ‖p‖² − 2 p·c + ‖c‖², an (N, m) matrix in one product
    p2 = _row_norms(pts) ** 2
    c2 = _row_norms(centres) ** 2
    d2 = p2[:, None] - 2.0 * pts @ centres.T + c2[None, :]
    np.maximum(d2, 0.0, out=d2)
    np.sqrt(d2, out=d2)
    d2 -= radius
    return _min_columns(d2)


def _min_columns(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row minimum of an (N, m) array with small m (faster than ``min(axis=1)`` here)."""
    out = x[:, 0].copy()
    for j in range(1, x.shape[1]):
        np.minimum(out, x[:, j], out=out)
    return out


def _cylinder_clearance(p, a, b, r):
    """Distance to a solid flat-ended cylinder (segment a–b, radius r), negative inside."""
    ba = b - a
    L = float(np.linalg.norm(ba))
    if L < 1e-12:
        return _row_norms(p - a) - r
    u = ba / L
    s = (p - a) @ u
    radial = _row_norms((p - a) - s[:, None] * u) - r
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
        return _row_norms(d) - shape.radius
    if isinstance(shape, coal.Sphere):
        return _row_norms(local) - shape.radius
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
