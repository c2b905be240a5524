r"""Occlusion shadows: what a depth camera cannot see behind a point is not free.

A depth pixel tells that its ray is free from the camera to the measured point p and that
something is at p; behind p the camera knows nothing. Following the depth-space approach
(Flacco et al., ICRA 2012, "A depth space approach to human-robot collision avoidance"),
the *shadow* of p is treated as occupied: the segment

    S(p) = { p + t û : 0 ≤ t ≤ L(p) },   û = (p − o) / ‖p − o‖,

with o the camera centre (p_rd of eq 24) and L(p) = min(``depth``, distance to the
workspace boundary along û, distance to the floor cut along û) [m]. A person seen from the
front is thus extended by ``depth`` (default 0.3 m, a person's thickness) behind the
surface the camera sees; ``depth = inf`` extends every shadow to the workspace limit.

Representation: octree cells. Every grid cell of side ``resolution`` (the obstacle octree's
own grid, cells [k·res, (k+1)·res) per axis) that a segment passes through is occupied; the
cells are found exactly by walking each ray slab by slab along its major axis (in one slab
the ray moves at most one cell along each other axis: the cells of a 3-D DDA, Amanatides &
Woo 1987, without its data-dependent choice of axis per step; numpy reference: the cells of
the midpoints between consecutive cell-boundary crossings; a ray exactly through a cell edge
or corner may differ there by the cells it only touches). The
cells are added to the cluster's octree, so every consumer of the obstacles (link distances,
end-effector repulsion, dampers, SSM, the remote sensing worker that rebuilds octrees from
``Obstacle.points``) sees the shadow without a change, and the octree's distances stay
conservative (a cell contains its part of the segment, so the distance to the cells is never
larger than to the shadow; the shadow cells' centres, which go into ``Obstacle.points``, are
within ``resolution·√3/2`` of it).

Why cells: a shadow volume per cluster (an extruded hull) fills the concave space between a
person's arm and body and is as costly to query; distances in depth space (Flacco et al.)
would change every consumer (link distances, end-effector repulsion, dampers, SSM, the remote
worker) and the test per cell — project the cell, scan its ≈ 25 pixels — costs as much as
the ≈ 25 rays that cross it, for every cell of the region, hidden or not. A per-tile
dedupe (one ray per 2×2 pixels, cells grown by one) would be conservative only with a
one-cell shell around every shadow (distances pessimistic by up to 2 cm, volume up) and
saves no more than the walk. Cells cost one walk of ≈ L/res slabs per pixel (compiled, all
clusters of a camera in one call) and reuse the octree query every consumer already makes.

The robot's own shadow: only points that the self-filter keeps cast shadows. The robot's
pixels (removed as the robot) cast none, so the space the arm hides is not blocked by a
phantom glued to the arm; shadow cells inside the robot's padded body (clearance ≤ the
filter's margin) are dropped like the points there, since that space holds the robot.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import fast
from .._validation import positive
from ..exceptions import InvalidParameterError
from . import _shadow_kernels

__all__ = ["boundary_cells", "cell_centres", "shadow_cells", "shadow_lengths"]

#: Largest dense occupancy grid [cells] the compiled walk allocates (else the numpy path).
_DENSE_SHADOW_CELLS = 16_000_000

#: Largest dense grid [cells] of :func:`boundary_cells` (beyond it every cell is kept).
_DENSE_BOUNDARY_CELLS = 8_000_000

#: The traverse kernel's arguments for "no body crop" (lr, centres, radius, first, margin,
#: limit = NaN).
_NO_CROP = (np.zeros(0), np.zeros((0, 3)), np.zeros(0), np.zeros(1, dtype=np.int64), 0.0, np.nan)

_NEIGHBOURS = np.array(
    [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if i or j or k]
)


def unique_cells(cells: NDArray[np.int64], return_index: bool = False):
    """The distinct rows of integer cells (N, 3) in lexicographic order, as
    ``np.unique(cells, axis=0[, return_index=True])`` gives them, through one int64 key per
    cell (the row-wise ``np.unique`` sorts a void view: ≈ 8× slower at 13,000 cells)."""
    c = np.asarray(cells, dtype=np.int64).reshape(-1, 3)
    if not len(c):
        return (c, np.zeros(0, dtype=np.int64)) if return_index else c
    lo = [int(c[:, j].min()) for j in range(3)]
    span = [int(c[:, j].max()) - lo[j] + 1 for j in range(3)]
    if span[0] * span[1] * span[2] >= 2**62:  # the key would overflow: the general path
        return np.unique(c, axis=0, return_index=return_index)
    key = ((c[:, 0] - lo[0]) * span[1] + (c[:, 1] - lo[1])) * span[2] + (c[:, 2] - lo[2])
    u, first = np.unique(key, return_index=True)
    rest, k2 = np.divmod(u, span[2])
    k0, k1 = np.divmod(rest, span[1])
    out = np.stack([k0 + lo[0], k1 + lo[1], k2 + lo[2]], axis=1)
    return (out, first) if return_index else out


def cell_centres(cells: NDArray[np.int64], resolution: float) -> NDArray[np.float64]:
    """Centres (k + ½)·res of integer cells (N, 3), shape (N, 3) [m]."""
    return (np.asarray(cells, dtype=np.float64) + 0.5) * resolution


def boundary_cells(occupied: ArrayLike, query: ArrayLike) -> NDArray[np.bool_]:
    r"""Which ``query`` cells lie on the boundary of the occupied set O = occupied ∪ query.

    A cell is *interior* when all 26 cells around it are in O, else on the boundary; the mask
    (M,) is True on the boundary. Dropping interior cells keeps every distance from outside:
    for x ∉ O its closest point y ∈ O lies on ∂O, and a cell whose 26 neighbours are all in O
    has its 3×3×3 block in O, so it holds no point of ∂O (its points are at ≥ res from the
    block's surface); y therefore lies in a boundary cell, which is kept, and
    dist(x, O) = dist(x, boundary cells). The robot never sits inside O (its padded body is
    cut out of the shadows and the clouds), so every link distance, witness, gradient,
    damper and SSM term built on the octree is unchanged, with fewer cells to build and to
    measure. A cell repeated in ``query`` is marked at its first row only.

    Args:
        occupied: Cells k (K, 3) (integers) of O that are not queried (the measured points).
        query: Cells (M, 3) to classify (the shadow cells).
    """
    return _boundary_and_first(occupied, query)[0]


def _boundary_and_first(
    occupied: ArrayLike, query: ArrayLike
) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.int64] | None]:
    """:func:`boundary_cells` (at first rows only), the mask of each cell's first row, and
    (compiled only, else None) the distinct cells of ``occupied`` and of the boundary query
    cells in :func:`~hrica.perception.pipeline.octree_of`'s order."""
    occ = np.ascontiguousarray(np.asarray(occupied, dtype=np.int64).reshape(-1, 3))
    qc = np.ascontiguousarray(np.asarray(query, dtype=np.int64).reshape(-1, 3))
    if not len(qc):
        return np.zeros(0, dtype=bool), np.zeros(0, dtype=bool), None
    if fast.enabled():
        mask, first, cells, ok = _shadow_kernels.boundary_kernel(occ, qc, _DENSE_BOUNDARY_CELLS)
        if ok:
            return mask, first, cells
    first = np.zeros(len(qc), dtype=bool)
    first[unique_cells(qc, return_index=True)[1]] = True
    lo = np.array([qc[:, j].min() for j in range(3)]) - 1
    span = np.array([qc[:, j].max() for j in range(3)]) - lo + 2
    if int(np.prod(span)) > _DENSE_BOUNDARY_CELLS:
        return first.copy(), first, None
    grid = np.zeros(tuple(int(x) for x in span), dtype=bool)
    grid[tuple((qc - lo).T)] = True
    rel = occ - lo
    inside = np.all((rel >= 0) & (rel < span), axis=1)
    grid[tuple(rel[inside].T)] = True
    full = np.ones(len(qc), dtype=bool)
    for d in _NEIGHBOURS:
        full &= grid[tuple((qc - lo + d).T)]
    return ~full & first, first, None


def shadow_lengths(
    points: NDArray[np.float64],
    dirs: NDArray[np.float64],
    depth: float,
    centre: NDArray[np.float64],
    radius: float,
    floor_z: float,
) -> NDArray[np.float64]:
    """L(p) = min(depth, exit from the ball ‖x − centre‖ ≤ radius, floor z = floor_z) [m], (N,).

    Points outside the ball or below the floor get 0 (no shadow).
    """
    w = points - centre
    b = np.einsum("ij,ij->i", w, dirs)
    c = np.einsum("ij,ij->i", w, w) - radius * radius
    disc = b * b - c
    inside = (c <= 0.0) & (points[:, 2] >= floor_z)
    t_ball = np.where(inside, -b + np.sqrt(np.maximum(disc, 0.0)), 0.0)
    length = np.minimum(t_ball, depth)
    down = dirs[:, 2] < 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(down, (floor_z - points[:, 2]) / np.where(down, dirs[:, 2], 1.0), np.inf)
    return np.maximum(np.minimum(length, t_floor), 0.0)


def shadow_cells(
    points: ArrayLike,
    origin: ArrayLike,
    depth: float,
    resolution: float,
    *,
    centre: ArrayLike = (0.0, 0.0, 0.0),
    radius: float = np.inf,
    floor_z: float = -np.inf,
    start: ArrayLike | None = None,
    stop: ArrayLike | None = None,
    capsules: tuple | None = None,
    labels: ArrayLike | None = None,
) -> NDArray[np.int64] | tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The grid cells k (k = ⌊x / res⌋, integers, shape (M, 3), distinct) of the shadows S(p).

    Every cell that a segment S(p) passes through, the cell of p itself included; centres by
    :func:`cell_centres`.

    Args:
        points: Measured points p, shape (N, 3) [m].
        origin: The camera centre o, shape (3,) [m].
        depth: Shadow depth [m] behind each point (> 0, ``inf`` = to the workspace limit).
        resolution: Cell side [m] (the octree's).
        centre, radius, floor_z: The workspace ball and floor cut that clip the shadows.
        start: Offsets t₀ ≥ 0 [m] per point (N,): only the part t ≥ t₀ of each segment is
            wanted (a caller that knows the part t < t₀ is of no interest skips it; a
            segment with t₀ ≥ L(p) gives no cell). Default 0: the whole segment.
        stop: Largest t [m] wanted per point (N,) (default L(p)); as ``start``.
        capsules: ``(a, u, inv_uu, radius, reach)``: segments a_k + s u_k (s ∈ [0, 1],
            ``inv_uu`` = 1/‖u_k‖², 0 for points) of radius r_k, shapes (m, 3), (m, 3), (m,),
            (m,), and a distance [m]: only the part of each shadow that can come within
            ``reach`` of these capsules is wanted. With e the shadow's end and c(e) its
            distance to them (1-Lipschitz along the ray), t ≤ L + reach − c(e).
        labels: Group of each point (N,) (integers, non-decreasing: the cluster of each
            point). Then the cells are distinct per group, in group order, and the result is
            ``(cells, groups)`` with the group of each cell (M,).

    Raises:
        InvalidParameterError: bad shapes, non-finite points, depth or resolution ≤ 0, an
            infinite depth without a finite workspace radius, a point at the camera centre.
    """
    p = np.ascontiguousarray(np.asarray(points, dtype=np.float64))
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidParameterError(f"points must have shape (N, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise InvalidParameterError("points contain NaN or inf")
    o = np.asarray(origin, dtype=np.float64)
    if o.shape != (3,) or not np.isfinite(o).all():
        raise InvalidParameterError(f"origin must be a finite (3,) point, got {np.shape(origin)}")
    res = positive(resolution, "resolution")
    depth = float(depth)
    if not depth > 0:
        raise InvalidParameterError(f"shadow depth must be > 0 [m] (or inf), got {depth!r}")
    if np.isinf(depth) and not np.isfinite(radius):
        raise InvalidParameterError("an infinite shadow depth needs a finite workspace radius")
    c = np.ascontiguousarray(np.asarray(centre, dtype=np.float64).reshape(3))
    t0 = np.zeros(len(p)) if start is None else np.asarray(start, dtype=np.float64).reshape(-1)
    if t0.shape != (len(p),) or not (t0 >= 0).all():
        raise InvalidParameterError(f"start must be (N,) offsets ≥ 0, got {np.shape(start)}")
    t1 = np.full(len(p), np.inf) if stop is None else np.asarray(stop, np.float64).reshape(-1)
    if t1.shape != (len(p),) or np.isnan(t1).any():
        raise InvalidParameterError(f"stop must be (N,) offsets, got {np.shape(stop)}")
    if labels is not None:
        labels = np.ascontiguousarray(np.asarray(labels, dtype=np.int64).reshape(-1))
        if labels.shape != (len(p),) or (len(p) > 1 and (np.diff(labels) < 0).any()):
            raise InvalidParameterError(
                f"labels must be (N,) non-decreasing integers, got {np.shape(labels)}"
            )
    if len(p) == 0:
        empty = np.zeros((0, 3), dtype=np.int64)
        return empty if labels is None else (empty, np.zeros(0, dtype=np.int64))
    d = p - o
    nrm = np.sqrt(np.einsum("ij,ij->i", d, d))
    if not (nrm > 0).all():
        raise InvalidParameterError("a point coincides with its camera centre")
    inv = 1.0 / res
    if capsules is None:
        la, lu, linv, lr, reach = np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), 0.0
    else:
        la, lu, linv, lr, reach = capsules
        la, lu = (np.ascontiguousarray(x, dtype=np.float64).reshape(-1, 3) for x in (la, lu))
        linv, lr = (np.ascontiguousarray(x, dtype=np.float64).reshape(-1) for x in (linv, lr))
        reach = float(reach)
    if fast.enabled():
        lab = np.zeros(len(p), dtype=np.int64) if labels is None else labels
        cells, lab, ok = _shadow_kernels.traverse_kernel(
            p, lab, o, depth, c, float(radius), float(floor_z), np.ascontiguousarray(t0),
            np.ascontiguousarray(t1), inv, _DENSE_SHADOW_CELLS, la, lu, linv, lr, reach,
            *_NO_CROP,
        )  # fmt: skip
        if ok:
            return cells if labels is None else (cells, lab)
    u = d / nrm[:, None]
    length = shadow_lengths(p, u, depth, c, float(radius), float(floor_z))
    if len(la):
        e = p + length[:, None] * u
        c_end = np.full(len(p), np.inf)
        for k in range(len(la)):
            s_k = np.clip(((e - la[k]) @ lu[k]) * linv[k], 0.0, 1.0)
            dist = np.linalg.norm(e - la[k] - s_k[:, None] * lu[k], axis=1) - lr[k]
            c_end = np.minimum(c_end, dist)
        length = np.minimum(length, length + reach - c_end)
    length = np.minimum(length, t1)
    keep = t0 < length
    p, u, length = p[keep] + t0[keep, None] * u[keep], u[keep], length[keep] - t0[keep]
    if labels is None:
        if not len(p):
            return np.zeros((0, 3), dtype=np.int64)
        return _shadow_cells_numpy(p, u, length, res)
    lab = labels[keep]
    groups = np.unique(lab)
    parts = [_shadow_cells_numpy(p[lab == g], u[lab == g], length[lab == g], res) for g in groups]
    cells = np.concatenate(parts) if parts else np.zeros((0, 3), dtype=np.int64)
    return cells, np.repeat(groups, [len(c) for c in parts]).astype(np.int64)


def _shadow_cells_numpy(
    p: NDArray[np.float64], u: NDArray[np.float64], length: NDArray[np.float64], res: float
) -> NDArray[np.int64]:
    """Reference: the cells of the points and of the midpoints between consecutive
    cell-boundary crossings of each segment."""
    inv = 1.0 / res
    m = int(np.ceil(float(length.max(initial=0.0)) * inv)) + 1
    ts = [np.zeros((len(p), 1)), length[:, None]]
    steps = np.arange(m)
    for j in range(3):
        uj = u[:, j]
        sgn = np.sign(uj)
        first = np.floor(p[:, j] * inv) + (sgn > 0)  # first boundary in the travel direction
        bounds = (first[:, None] + sgn[:, None] * steps[None, :]) * res
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (bounds - p[:, j, None]) / uj[:, None]
        ts.append(np.where((sgn[:, None] != 0) & (t > 0) & (t < length[:, None]), t, np.inf))
    t_all = np.sort(np.concatenate(ts, axis=1), axis=1)
    mid = 0.5 * (t_all[:, 1:] + t_all[:, :-1])
    ok = (t_all[:, 1:] <= length[:, None]) & (t_all[:, 1:] > t_all[:, :-1])
    rows, cols = np.nonzero(ok)
    q = p[rows] + mid[rows, cols, None] * u[rows]
    cells = np.concatenate([np.floor(p * inv), np.floor(q * inv)]).astype(np.int64)
    return unique_cells(cells)
