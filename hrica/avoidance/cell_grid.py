r"""Link distances to a sensed obstacle's octree cells without Coal (compiled, exact).

A ``coal.OcTree`` made from points at resolution ``res`` (``Obstacle.from_points``, the
perception's clusters) is the union of the cubic cells [k res, (k + 1) res]³ with
k = ⌊p / res⌋ that hold a point (octomap's keys; merged nodes are unions of such cells), and
Coal's distance of a shape to it is the smallest distance to one of those cells. The
:class:`CellGrid` of an obstacle holds the same cells as a dense occupancy grid over the
points' box, grouped into bricks of 8³ cells with their tight boxes.

:func:`grid_pairs` then measures every link axis a–b (radius r) left open by the pass of
:mod:`~hrica.avoidance.primitive_pairs` against one obstacle: bricks ordered by their exact
segment–box distance (a lower bound of every cell inside), cells of a brick skipped when the
distance of their centre minus the half diagonal res √3 / 2 cannot beat the best so far, and
the exact segment–cell distance (:func:`~hrica.geometry.closest.closest_segment_box`) for the
rest — the minimum over the cells, as Coal computes it (tested against Coal to 1e-9 m;
where several cells are equally close the witness may be another of them). η = δ − r, the
witnesses and ∇η are formed as in the primitive pass; a contact (η ≤ 0) is left to Coal.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import coal
import numpy as np
from numpy.typing import NDArray

from .. import fast
from ..geometry.closest import closest_segment_box, closest_segment_point
from .primitive_pairs import COAL, FREE, _write_hit

__all__ = ["CellGrid", "build_grid", "cell_grid", "grid_pairs"]

BRICK = 8  # cells per brick side
MAX_CELLS = 8_000_000  # a larger grid is not built (Coal measures such an obstacle)


class CellGrid(NamedTuple):
    """The occupied octree cells of one obstacle.

    Attributes:
        occ: 1 where a cell holds a point, shape (n_x, n_y, n_z) (uint8).
        k0: Key ⌊p / res⌋ of cell index 0, shape (3,).
        res: Cell size [m].
        bricks: Per brick: number of cells, first and last index (tight), shape (n_b, 7).
        boxes: Per brick: its cells' box, lower then upper corner, shape (n_b, 6) [m].
    """

    occ: NDArray[np.uint8]
    k0: NDArray[np.int64]
    res: float
    bricks: NDArray[np.int64]
    boxes: NDArray[np.float64]


def _build(points, res, brick, max_cells):
    """(occ, k0, bricks, boxes) of the cells of ``points``; empty arrays when too large."""
    inv = 1.0 / res  # octomap's key: ⌊coord · (1 / res)⌋
    n = points.shape[0]
    keys = np.empty((n, 3), dtype=np.int64)
    lo = np.full(3, np.iinfo(np.int64).max)
    hi = np.full(3, np.iinfo(np.int64).min)
    for p in range(n):
        for j in range(3):
            k = int(math.floor(points[p, j] * inv))  # noqa: RUF046 (an int for numba)
            keys[p, j] = k
            lo[j] = min(lo[j], k)
            hi[j] = max(hi[j], k)
    nx, ny, nz = hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1
    if n == 0 or nx * ny * nz > max_cells:
        return (np.zeros((0, 0, 0), dtype=np.uint8), lo, np.zeros((0, 7), dtype=np.int64),
                np.zeros((0, 6)))  # fmt: skip
    occ = np.zeros((nx, ny, nz), dtype=np.uint8)
    bx, by, bz = (nx + brick - 1) // brick, (ny + brick - 1) // brick, (nz + brick - 1) // brick
    stats = np.zeros((bx * by * bz, 7), dtype=np.int64)
    for b in range(bx * by * bz):
        stats[b, 1], stats[b, 2], stats[b, 3] = nx, ny, nz
        stats[b, 4], stats[b, 5], stats[b, 6] = -1, -1, -1
    for p in range(n):
        i, j, k = keys[p, 0] - lo[0], keys[p, 1] - lo[1], keys[p, 2] - lo[2]
        if occ[i, j, k]:
            continue
        occ[i, j, k] = 1
        b = ((i // brick) * by + j // brick) * bz + k // brick
        stats[b, 0] += 1
        stats[b, 1], stats[b, 2], stats[b, 3] = (
            min(stats[b, 1], i),
            min(stats[b, 2], j),
            min(stats[b, 3], k),
        )
        stats[b, 4], stats[b, 5], stats[b, 6] = (
            max(stats[b, 4], i),
            max(stats[b, 5], j),
            max(stats[b, 6], k),
        )
    m = 0
    for b in range(stats.shape[0]):
        if stats[b, 0] > 0:
            m += 1
    bricks = np.empty((m, 7), dtype=np.int64)
    boxes = np.empty((m, 6))
    m = 0
    for b in range(stats.shape[0]):
        if stats[b, 0] > 0:
            bricks[m] = stats[b]
            for j in range(3):
                boxes[m, j] = (lo[j] + stats[b, 1 + j]) * res
                boxes[m, 3 + j] = (lo[j] + stats[b, 4 + j] + 1) * res
            m += 1
    return occ, lo, bricks, boxes


def build_grid(points: NDArray[np.float64], res: float) -> CellGrid | None:
    """The :class:`CellGrid` of ``points`` (N, 3) [m] at ``res`` [m] (compiled when
    :mod:`hrica.fast` is on), or ``None`` when the grid would exceed 8 million cells or the
    points are not finite (Coal then measures the obstacle)."""
    pts = np.ascontiguousarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or not len(pts) or not np.isfinite(pts).all():
        return None
    if not res > 0.0 or float(np.abs(pts).max()) / res > 2.0**40:  # keys must fit int64
        return None
    fn = _compiled()[0] if fast.enabled() else _build
    occ, k0, bricks, boxes = fn(pts, float(res), BRICK, MAX_CELLS)
    if occ.size == 0:
        return None
    return CellGrid(occ, k0, float(res), bricks, boxes)


def cell_grid(obs) -> CellGrid | None:
    """The cell grid of a sensed octree obstacle (built once, kept on the obstacle), or
    ``None`` when the grid does not describe its geometry (not an octree of its points at its
    resolution with the identity placement, or too large)."""
    geom = obs.geometry
    if (
        obs.points is None
        or obs.resolution is None
        or not isinstance(geom, coal.OcTree)
        or not obs.placement.isIdentity()
    ):
        return None
    cached = obs.__dict__.get("_cell_grid")
    if cached is not None and cached[0] is obs.points and cached[1] is geom:
        return cached[2]
    grid = None
    if geom.getResolution() == obs.resolution:
        grid = build_grid(obs.points, obs.resolution)
    obs.__dict__["_cell_grid"] = (obs.points, geom, grid)
    return grid


def grid_pairs(G, Li, Lf, k, occ, k0, res, bricks, boxes, cutoff, prev, status, out, J,
               support):  # fmt: skip
    """Measure the ``COAL`` pairs (i, k) of capsule links against the cells (see the module
    docstring), writing ``HIT`` / ``FREE`` and the results in place like
    :func:`~hrica.avoidance.primitive_pairs.primitive_pairs`; contacts stay ``COAL``.

    ``prev`` (n_l, 3): a point of an occupied cell per link (last cycle's witness; NaN when
    none) whose distance to the axis bounds the answer from above; the witness of each pair
    found in range is written back into it. Returns the number of pairs it resolved
    (``HIT`` or ``FREE``).
    """
    n_l = Li.shape[0]
    nb = bricks.shape[0]
    a = np.empty(3)
    b = np.empty(3)
    cc = np.empty(3)
    H = np.zeros((3, 4))
    H[0, 0], H[1, 1], H[2, 2] = 1.0, 1.0, 1.0
    half = np.empty(3)
    half[:] = 0.5 * res
    lbs = np.empty(nb)
    cand = np.empty((BRICK * BRICK * BRICK, 4))  # a brick's cells: centre distance, indices
    reach = 0.5 * math.sqrt(3.0) * res  # centre to corner of a cell
    done = 0
    for i in range(n_l):
        if status[i, k] != COAL or Lf[i, 3] == 0.0:  # not a capsule: Coal
            continue
        g = Li[i, 0]
        h = Lf[i, 0]
        r_l = Lf[i, 1]
        for j in range(3):
            a[j] = G[g, 9 + j] - h * G[g, 6 + j]
            b[j] = G[g, 9 + j] + h * G[g, 6 + j]
        best = cutoff + r_l  # an axis distance at or beyond it is free
        bound = best
        if prev[i, 0] == prev[i, 0]:  # the distance to a point of a cell bounds it from above
            x0, x1, x2, y0, y1, y2 = closest_segment_point(a, b, prev[i])
            bound = min(best, math.sqrt((x0 - y0) ** 2 + (x1 - y1) ** 2 + (x2 - y2) ** 2))
        # the bricks: a lower bound of each (its centre's distance minus its half diagonal)
        for q in range(nb):
            for j in range(3):
                cc[j] = 0.5 * (boxes[q, j] + boxes[q, 3 + j])
            x0, x1, x2, y0, y1, y2 = closest_segment_point(a, b, cc)
            dq = math.sqrt((x0 - y0) ** 2 + (x1 - y1) ** 2 + (x2 - y2) ** 2)
            e0 = boxes[q, 3] - boxes[q, 0]
            e1 = boxes[q, 4] - boxes[q, 1]
            e2 = boxes[q, 5] - boxes[q, 2]
            lbs[q] = dq - 0.5 * math.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        order = np.argsort(lbs)
        found = False
        bx0 = bx1 = bx2 = by0 = by1 = by2 = 0.0
        for q in order:
            if lbs[q] >= min(best, bound):
                break
            # pass 1: the distance of each occupied cell's centre (an upper bound of its own)
            m = 0
            for ci in range(bricks[q, 1], bricks[q, 4] + 1):
                for cj in range(bricks[q, 2], bricks[q, 5] + 1):
                    for ck in range(bricks[q, 3], bricks[q, 6] + 1):
                        if occ[ci, cj, ck] == 0:
                            continue
                        cc[0] = (k0[0] + ci + 0.5) * res
                        cc[1] = (k0[1] + cj + 0.5) * res
                        cc[2] = (k0[2] + ck + 0.5) * res
                        x0, x1, x2, y0, y1, y2 = closest_segment_point(a, b, cc)
                        dc = math.sqrt((x0 - y0) ** 2 + (x1 - y1) ** 2 + (x2 - y2) ** 2)
                        bound = min(bound, dc)
                        cand[m, 0], cand[m, 1], cand[m, 2], cand[m, 3] = dc, cc[0], cc[1], cc[2]
                        m += 1
            # pass 2: the exact distance of the cells that can beat the best so far
            for c in range(m):
                if cand[c, 0] - reach >= min(best, bound + 1e-12):
                    continue
                H[0, 3], H[1, 3], H[2, 3] = cand[c, 1], cand[c, 2], cand[c, 3]
                x0, x1, x2, y0, y1, y2 = closest_segment_box(a, b, H, half)
                delta = math.sqrt((x0 - y0) ** 2 + (x1 - y1) ** 2 + (x2 - y2) ** 2)
                if delta < best:
                    best, found = delta, True
                    bx0, bx1, bx2, by0, by1, by2 = x0, x1, x2, y0, y1, y2
        if not found:
            status[i, k] = FREE
            done += 1
            continue
        if not best - r_l > 0.0:  # contact: Coal's contact handling
            continue
        _write_hit(status, out, J, support, i, k, Li[i, 1], bx0, bx1, bx2, by0, by1, by2, best,
                   0.0, r_l)  # fmt: skip
        prev[i, 0], prev[i, 1], prev[i, 2] = by0, by1, by2
        done += 1
    return done


_kernels: list = []


def _compiled():
    """(build, grid_pairs) compiled with Numba (on first use)."""
    if not _kernels:
        import numba

        from ..geometry import closest as cl
        from .primitive_pairs import _jit_closest

        jit = numba.njit(cache=True)
        g = dict(globals())
        g.update(_jit_closest(numba, cl))
        _kernels.append(jit(_build))
        _kernels.append(jit(type(grid_pairs)(grid_pairs.__code__, g, "grid_pairs")))
    return _kernels


def compiled_grid_pairs():
    """The compiled :func:`grid_pairs`, or ``None`` when :mod:`hrica.fast` is off."""
    return _compiled()[1] if fast.enabled() else None
