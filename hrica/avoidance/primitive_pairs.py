r"""All link–obstacle pairs of known primitive shapes in one pass (closed form, no Coal).

:func:`primitive_pairs` visits every (link L, obstacle O) pair once:

1. the bounding-box test of :class:`~hrica.avoidance.LinkDistanceCalculator`: per axis the
   boxes of the capsule (centre c, half extents h |z_i| + r) and of the obstacle
   (``Obstacle.bounds`` moved by its placement: centre M m, half extents |R| e) are
   g_i = max(|c_i − m_i| − e_i − f_i, 0) apart, and ‖g‖ ≥ η_lim + 10⁻⁶ proves the pair free
   (status ``PRUNED``);
2. a capsule or sphere link against a sphere, capsule or box obstacle: the closest points x on
   the link axis and y on the obstacle's core (centre, axis segment or box) of
   :mod:`hrica.geometry.closest`, δ = ‖x − y‖, η = δ − R_O − r_L,
   n = (x − y)/δ, p_O = y + R_O n, p_L = x − r_L n — the same distance, witnesses and normal as
   Coal's query of the axis moved out by r_L (tested against Coal to 1e-9 m);
   η ≥ η_lim: ``FREE``; 0 < η < η_lim: ``HIT``, with ∇η = J_p(p_L)ᵀ n = [J_v; J_ω]ᵀ [n; p_L × n]
   restricted to the columns of the joints supporting the link (as ``_gradients``);
3. everything else — another shape (octree, cylinder, convex, ...), a link that is not a
   capsule, or a contact η ≤ 0 (whose normal and witnesses Coal's own contact handling
   gives) — ``COAL``: the caller measures it with Coal as before.

The function is written once, in Python, on floats and numpy arrays; with :mod:`hrica.fast`
enabled the caller runs its Numba compilation (``compiled``), otherwise it does not call it at
all and every pair goes through Coal. Tests check the interpreted and the compiled function
give the same numbers and both agree with Coal.

Placements are read from Pinocchio's own storage: :func:`placement_view` maps the
``GeometryData.oMg`` vector (one SE3 per object: R column-major, then t; 12 doubles) as a
numpy array once, after checking the layout against ``SE3.homogeneous``, so a cycle reads all
link placements without a Python call per link.
"""

from __future__ import annotations

import ctypes
import itertools
import math

import coal
import numpy as np
from numpy.typing import NDArray

from .. import fast
from ..geometry.closest import closest_segment_box, closest_segment_point, closest_segment_segment

__all__ = [
    "BOX",
    "CAPSULE",
    "COAL",
    "FREE",
    "HIT",
    "OTHER",
    "PRUNED",
    "SPHERE",
    "ObstacleRows",
    "compiled",
    "local_bounds",
    "placement_view",
    "primitive_extents",
    "primitive_kind",
    "primitive_pairs",
]

OTHER, SPHERE, CAPSULE, BOX = 0, 1, 2, 3  # obstacle kinds
FREE, HIT, COAL, PRUNED = 0, 1, 2, 3  # pair status


def primitive_kind(geometry) -> tuple[int, tuple[float, float, float]]:
    """(kind, parameters) of a Coal geometry: sphere (R, 0, 0), capsule (R, h, 0) (h the
    half-length), box (half extents), or (OTHER, zeros)."""
    if isinstance(geometry, coal.Sphere):
        return SPHERE, (float(geometry.radius), 0.0, 0.0)
    if isinstance(geometry, coal.Capsule):
        return CAPSULE, (float(geometry.radius), float(geometry.halfLength), 0.0)
    if isinstance(geometry, coal.Box):
        h = geometry.halfSide
        return BOX, (float(h[0]), float(h[1]), float(h[2]))
    return OTHER, (0.0, 0.0, 0.0)


def primitive_extents(kind: int, par) -> tuple[float, float, float]:
    """Half extents of the box of a sphere, capsule or box (``primitive_kind``, kind ≠
    ``OTHER``) around its frame's origin, from its sizes — read each cycle, since a shape's
    sizes may change in place after ``Obstacle.bounds`` was set; zeros for ``OTHER``."""
    a, b, c = par
    if kind == SPHERE:
        return a, a, a
    if kind == CAPSULE:
        return a, a, b + a
    if kind == BOX:
        return a, b, c
    return 0.0, 0.0, 0.0


def local_bounds(geometry, bounds) -> NDArray[np.float64] | None:
    """Corners ``[min, max]`` (2, 3) of a box containing the shape in its frame: from its
    sizes for a sphere, capsule or box (:func:`primitive_extents`), else ``bounds``."""
    kind, par = primitive_kind(geometry)
    if kind == OTHER:
        return bounds
    e = primitive_extents(kind, par)
    return np.array([[-e[0], -e[1], -e[2]], [e[0], e[1], e[2]]])


def placement_view(placements) -> NDArray[np.float64] | None:
    """A (n, 12) numpy view of a Pinocchio ``StdVec_SE3`` (R column-major, then t), or
    ``None`` when its memory is not laid out that way. The caller keeps the owner alive."""
    n = len(placements)
    if n == 0:
        return None
    try:
        addr = [placements[i].rotation.__array_interface__["data"][0] for i in range(n)]
        t0 = placements[0].translation.__array_interface__["data"][0]
    except Exception:  # pragma: no cover - another binding
        return None
    if t0 - addr[0] != 72 or any(b - a != 96 for a, b in itertools.pairwise(addr)):
        return None
    view = np.frombuffer((ctypes.c_double * (12 * n)).from_address(addr[0]), dtype=np.float64)
    view = view.reshape(n, 12)
    for i in range(n):
        H = placements[i].homogeneous
        if not (
            np.array_equal(view[i, :9].reshape(3, 3, order="F"), H[:3, :3])
            and np.array_equal(view[i, 9:], H[:3, 3])
        ):
            return None  # pragma: no cover - layout differs
    return view


def _write_hit(status, out, J, support, i, k, j, x0, x1, x2, y0, y1, y2, delta, r_o, r_l):
    """Pair (i, k) in range from its closest pair x (link axis), y (obstacle core) at δ:
    η = δ − R_O − r_L, n = (x − y)/δ, p_O = y + R_O n, p_L = x − r_L n and
    ∇η = [J_v; J_ω]ᵀ [n; p_L × n] on the columns of the joints moving joint j, written into
    ``out[i, k]`` = (η, p_L, p_O, n, ∇η)."""
    n0, n1, n2 = (x0 - y0) / delta, (x1 - y1) / delta, (x2 - y2) / delta
    q0, q1, q2 = x0 - r_l * n0, x1 - r_l * n1, x2 - r_l * n2
    o = out[i, k]
    status[i, k] = HIT
    o[0] = delta - r_o - r_l
    o[1], o[2], o[3] = q0, q1, q2
    o[4], o[5], o[6] = y0 + r_o * n0, y1 + r_o * n1, y2 + r_o * n2
    o[7], o[8], o[9] = n0, n1, n2
    w3, w4, w5 = q1 * n2 - q2 * n1, q2 * n0 - q0 * n2, q0 * n1 - q1 * n0
    for col in range(out.shape[2] - 10):
        s = (
            J[0, col] * n0 + J[1, col] * n1 + J[2, col] * n2
            + J[3, col] * w3 + J[4, col] * w4 + J[5, col] * w5
        )  # fmt: skip
        o[10 + col] = s * support[j, col]


def _pairs(G, Li, Lf, Ob, skip2, cutoff, J, support, status, out):
    """The pass over all pairs (see the module docstring).

    Args:
        G: Link placements (n_g, 12), R column-major then t (:func:`placement_view`).
        Li: Per link (n_l, 2): its row in ``G`` and its joint.
        Lf: Per link (n_l, 4): half-length h, radius r, box padding (r, or 0 for a point),
            1.0 for a capsule or sphere (else 0.0: Coal).
        Ob: Per obstacle (n_o, 23): kind, 1.0 if it has a box, pose (3, 4) row-major,
            parameters (3), box corners (2, 3) in its frame (:func:`obstacle_rows`).
        skip2: (η_lim + margin)²: a pair whose boxes are that far apart is ``PRUNED``.
        cutoff: η_lim: ``FREE`` at or beyond it.
        J: World-frame joint Jacobian [J_v; J_ω] (6, nv) (``data.J``).
        support: (njoints, nv) 1.0 on the columns of the joints moving joint j.
        status: Output, (n_l, n_o) int8.
        out: Output, (n_l, n_o, 10 + nv): η (cutoff where not ``HIT``), p_L, p_O, n, ∇η
            (nv = 0: no gradients); zeros where not ``HIT``.

    Returns:
        The number of ``COAL`` pairs.
    """
    n_l = Li.shape[0]
    n_o = Ob.shape[0]
    out[:] = 0.0
    n_coal = 0
    a = np.empty(3)
    b = np.empty(3)
    c2 = np.empty(3)
    d2 = np.empty(3)
    # the obstacles' boxes in the base frame: centre M m and half extents |R| e
    boxes = np.empty((n_o, 6))
    for k in range(n_o):
        if Ob[k, 1] != 0.0:
            H = Ob[k, 2:14].reshape(3, 4)
            lo = Ob[k, 17:20]
            hi = Ob[k, 20:23]
            m0, m1, m2 = 0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), 0.5 * (lo[2] + hi[2])
            e0, e1, e2 = 0.5 * (hi[0] - lo[0]), 0.5 * (hi[1] - lo[1]), 0.5 * (hi[2] - lo[2])
            for r in range(3):
                boxes[k, r] = H[r, 0] * m0 + H[r, 1] * m1 + H[r, 2] * m2 + H[r, 3]
                boxes[k, 3 + r] = abs(H[r, 0]) * e0 + abs(H[r, 1]) * e1 + abs(H[r, 2]) * e2
    for i in range(n_l):
        g = Li[i, 0]
        h = Lf[i, 0]
        r_l = Lf[i, 1]
        is_cap = Lf[i, 3] != 0.0
        c0, c1, c2_ = G[g, 9], G[g, 10], G[g, 11]
        z0, z1, z2 = h * G[g, 6], h * G[g, 7], h * G[g, 8]  # h R[:, 2]
        f0, f1, f2 = abs(z0) + Lf[i, 2], abs(z1) + Lf[i, 2], abs(z2) + Lf[i, 2]
        a[0], a[1], a[2] = c0 - z0, c1 - z1, c2_ - z2
        b[0], b[1], b[2] = c0 + z0, c1 + z1, c2_ + z2
        for k in range(n_o):
            out[i, k, 0] = cutoff
            if is_cap and Ob[k, 1] != 0.0:
                g0 = abs(c0 - boxes[k, 0]) - f0 - boxes[k, 3]
                g1 = abs(c1 - boxes[k, 1]) - f1 - boxes[k, 4]
                g2 = abs(c2_ - boxes[k, 2]) - f2 - boxes[k, 5]
                g0 = g0 if g0 > 0.0 else 0.0
                g1 = g1 if g1 > 0.0 else 0.0
                g2 = g2 if g2 > 0.0 else 0.0
                if g0 * g0 + g1 * g1 + g2 * g2 >= skip2:
                    status[i, k] = PRUNED
                    continue
            kind = int(Ob[k, 0])
            if not is_cap or kind == OTHER:
                status[i, k] = COAL
                n_coal += 1
                continue
            H = Ob[k, 2:14].reshape(3, 4)
            r_o = 0.0
            if kind == SPHERE:
                r_o = Ob[k, 14]
                c2[0], c2[1], c2[2] = H[0, 3], H[1, 3], H[2, 3]
                x0, x1, x2, y0, y1, y2 = closest_segment_point(a, b, c2)
            elif kind == CAPSULE:
                r_o = Ob[k, 14]
                ho = Ob[k, 15]
                for r in range(3):
                    c2[r] = H[r, 3] - ho * H[r, 2]
                    d2[r] = H[r, 3] + ho * H[r, 2]
                x0, x1, x2, y0, y1, y2 = closest_segment_segment(a, b, c2, d2)
            else:
                x0, x1, x2, y0, y1, y2 = closest_segment_box(a, b, H, Ob[k, 14:17])
            v0, v1, v2 = x0 - y0, x1 - y1, x2 - y2
            delta = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            d = delta - r_o - r_l
            if d >= cutoff:
                status[i, k] = FREE
                continue
            if not d > 0.0:  # contact: Coal's contact handling
                status[i, k] = COAL
                n_coal += 1
                continue
            _write_hit(status, out, J, support, i, k, Li[i, 1], x0, x1, x2, y0, y1, y2, delta,
                       r_o, r_l)  # fmt: skip
    return n_coal


class ObstacleRows:
    """The obstacles as the (n_o, 23) rows :func:`primitive_pairs` reads: kind, box flag,
    pose (3, 4), parameters, box corners. Rebuilt each call: a pose, the bounds or the sizes of
    a shape (``sphere.radius = r``) may change between cycles."""

    def build(self, obstacles, sensed_as_other: bool = False) -> NDArray[np.float64]:
        """Rows of ``obstacles``; ``sensed_as_other``: obstacles with points are ``OTHER``
        and have no box (the sphere method measures them)."""
        rows: list[float] = []
        for o in obstacles:
            kind, par = primitive_kind(o.geometry)
            sensed = sensed_as_other and o.points is not None
            known = kind != OTHER
            bounds = o.bounds
            rows.append(0.0 if sensed else float(kind))
            rows.append(0.0 if (bounds is None and not known) or sensed else 1.0)
            rows += o.placement.homogeneous[:3].ravel().tolist()
            rows += par
            if known:  # the box of the sizes as they are now
                e = primitive_extents(kind, par)
                rows += [-e[0], -e[1], -e[2], e[0], e[1], e[2]]
            else:
                rows += _NO_BOX if bounds is None else bounds.ravel().tolist()
        return np.array(rows).reshape(len(obstacles), 23)


_NO_BOX = [0.0] * 6
# the rows of the last pass, with its output buffer: the end-effector repulsion of the same
# cycle (given that cycle's LinkDistances, whose arrays are views of that buffer) reuses them
_last: tuple = (None, None)


def remember(out: NDArray[np.float64], rows: NDArray[np.float64]) -> None:
    """Keep ``rows`` as those of the pass that wrote ``out``."""
    global _last
    _last = (out, rows)


def rows_of(array: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The rows of the pass whose output buffer ``array`` is a view of, or ``None``."""
    last = _last  # one read: the pair stays consistent
    return last[1] if last[0] is not None and array.base is last[0] else None


primitive_pairs = _pairs  # the readable definition (interpreted)
_compiled = None


def compiled():
    """The Numba compilation of :func:`primitive_pairs` (compiled on first use), or ``None``
    when :mod:`hrica.fast` is off or Numba is missing."""
    global _compiled
    if not fast.enabled():
        return None
    if _compiled is None:
        import numba

        _compiled = _build_compiled(numba)
    return _compiled


def _jit_closest(numba, cl) -> dict:
    """The closest-point functions and :func:`_write_hit` compiled, by name (for the
    globals of a kernel compiled from its Python source)."""
    from ..geometry import compiled_closest

    return {"_write_hit": numba.njit(cache=True)(_write_hit), **compiled_closest()}


def _build_compiled(numba):
    """Compile :func:`_pairs` with its closest-point functions compiled too."""
    from ..geometry import closest as cl

    g = dict(globals())
    g.update(_jit_closest(numba, cl))
    return numba.njit(cache=True)(type(_pairs)(_pairs.__code__, g, "primitive_pairs"))
