"""Optional compiled kernels (Numba) for the per-point loops of the perception pipeline.

Numba is optional: ``pip install numba`` (extra ``hrica[fast]``). Without it, or with the
switch :mod:`hrica.fast` off (``HRICA_FAST=0``), every caller uses its numpy path, which
computes the same thing; the tests check that both agree. The kernels are compiled on first
use and cached on disk.
"""

from __future__ import annotations

import warnings

import numpy as np

from .. import fast

try:  # the import probe: numba is optional
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = [
    "HAVE_NUMBA",
    "back_project_crop",
    "ball_indices",
    "classify_units",
    "compiled_kernels",
    "empty_box",
    "grow_box",
    "voxel_clusters",
    "voxel_components",
]

#: True when the compiled kernels are available (Numba imports).
HAVE_NUMBA = numba is not None


def compiled_kernels(enabled: bool | None = None) -> bool:
    """Deprecated: use :func:`hrica.fast.enabled` / :func:`hrica.fast.set_enabled`.

    Whether the compiled paths run; ``enabled`` switches them (all of hrica's, not only the
    pipeline's) on or off. Returns the state after the call.
    """
    warnings.warn(
        "hrica.perception.compiled_kernels is deprecated: use hrica.fast.enabled(), "
        "hrica.fast.set_enabled(flag) or the context manager hrica.fast.disabled()",
        DeprecationWarning,
        stacklevel=2,
    )
    if enabled is not None:
        fast.set_enabled(enabled)
    return fast.enabled()


#: Added to every step of the carried distance bounds of :func:`classify_units` [m], so
#: that round-off can never skip a unit that is within a threshold.
_BOUND_SLACK = 1e-9

if HAVE_NUMBA:

    @numba.njit(cache=True)
    def _seg_dist2(px, py, pz, ax, ay, az, ux, uy, uz, inv_uu):  # pragma: no cover - compiled
        """‖p − seg‖² for the segment a + s u, s ∈ [0, 1] (``inv_uu`` = 1/‖u‖², 0 if u = 0)."""
        wx, wy, wz = px - ax, py - ay, pz - az
        s = (wx * ux + wy * uy + wz * uz) * inv_uu
        if s < 0.0:
            s = 0.0
        elif s > 1.0:
            s = 1.0
        dx, dy, dz = wx - s * ux, wy - s * uy, wz - s * uz
        return dx * dx + dy * dy + dz * dz

    @numba.njit(cache=True)
    def empty_box():  # pragma: no cover - compiled
        """An empty integer box (lo, hi), shapes (3,): lo = +max, hi = −max."""
        lo = np.full(3, np.iinfo(np.int64).max, dtype=np.int64)
        hi = np.full(3, np.iinfo(np.int64).min, dtype=np.int64)
        return lo, hi

    @numba.njit(cache=True)
    def grow_box(lo, hi, k0, k1, k2, pad):  # pragma: no cover - compiled
        """Grow the box (lo, hi) in place to hold the cell k ± ``pad`` (per axis)."""
        lo[0] = min(lo[0], k0 - pad)
        lo[1] = min(lo[1], k1 - pad)
        lo[2] = min(lo[2], k2 - pad)
        hi[0] = max(hi[0], k0 + pad)
        hi[1] = max(hi[1], k1 + pad)
        hi[2] = max(hi[2], k2 + pad)

    @numba.njit(cache=True)
    def ball_indices(pts, c, r2, floor_z):  # pragma: no cover - compiled
        """Indices of the points with ‖p − c‖² ≤ r² and z ≥ floor_z."""
        n = pts.shape[0]
        out = np.empty(n, dtype=np.int64)
        k = 0
        for i in range(n):
            dx = pts[i, 0] - c[0]
            dy = pts[i, 1] - c[1]
            dz = pts[i, 2] - c[2]
            if dx * dx + dy * dy + dz * dz <= r2 and pts[i, 2] >= floor_z:
                out[k] = i
                k += 1
        return out[:k].copy()

    @numba.njit(cache=True)
    def _spheres_within(px, py, pz, lo, hi, centres, radius, thr):  # pragma: no cover
        """Whether some sphere j in ``lo:hi`` has ‖p − c_j‖ − r_j ≤ thr (thr ≥ 0)."""
        for e in range(lo, hi):
            dx = px - centres[e, 0]
            dy = py - centres[e, 1]
            dz = pz - centres[e, 2]
            t = thr + radius[e]
            if dx * dx + dy * dy + dz * dz <= t * t:
                return True
        return False

    @numba.njit(cache=True)
    def classify_units(
        pts, la, lu, linv, lr, lrs, centres, radius, first, margin, eta
    ):  # pragma: no cover - compiled
        """Robot (c ≤ margin) and near (margin < c ≤ η) masks of the points.

        Units k (links) have a segment a_k + s u_k (s ∈ [0, 1]), an inner radius r_k and an
        outer radius r_s,k. A unit with an empty range ``first[k]:first[k + 1]`` is the
        capsule of radius r_k = r_s,k; otherwise it is its spheres ``centres[first[k]:
        first[k + 1]]`` of ``radius``, which cover the capsule of radius r_k and lie inside
        the one of radius r_s,k: with the segment distance s, s − r_s,k > t ⇒ no sphere is
        within t and s − r_k ≤ t ⇒ one is, and only the points in between are measured
        sphere by sphere. The answer needs only "is some unit within max(η, margin)" and
        "is some unit within the margin", so after the first unit within η only the margin
        is tested, and the first unit within the margin ends the point (the unit of the previous
        robot point is tried first: image neighbours usually share it). Consecutive points are
        mostly image neighbours, so a lower bound of each unit's distance is carried from
        point to point (1-Lipschitz: it drops by the step ‖p_i − p_{i−1}‖, plus
        :data:`_BOUND_SLACK` against round-off) and a unit is measured only when its bound
        does not already exceed the threshold.
        """
        n = pts.shape[0]
        m = la.shape[0]
        robot = np.zeros(n, dtype=np.bool_)
        near = np.zeros(n, dtype=np.bool_)
        thr1 = max(eta, margin)
        last = 0  # the unit that made the previous robot point (neighbours share it)
        # lower bounds L_k ≤ s_k(p) − r_s,k at the current point, carried along the points:
        # each s_k is 1-Lipschitz, so L_k − ‖p_i − p_{i−1}‖ bounds it at the next point
        bound = np.full(m, -np.inf)
        qx = qy = qz = 0.0
        for i in range(n):
            px, py, pz = pts[i, 0], pts[i, 1], pts[i, 2]
            dx, dy, dz = px - qx, py - qy, pz - qz
            step = np.sqrt(dx * dx + dy * dy + dz * dz) + _BOUND_SLACK
            qx, qy, qz = px, py, pz
            for k in range(m):
                bound[k] -= step
            within = False
            for jj in range(m):
                # units in the order last, 0, 1, …: the answer does not depend on it
                if jj == 0:
                    k = last
                elif jj - 1 < last:
                    k = jj - 1
                else:
                    k = jj
                if bound[k] > (margin if within else thr1):
                    continue  # no sphere (or the capsule) of the unit is within reach
                s2 = _seg_dist2(
                    px, py, pz, la[k, 0], la[k, 1], la[k, 2], lu[k, 0], lu[k, 1], lu[k, 2],
                    linv[k],
                )  # fmt: skip
                bound[k] = np.sqrt(s2) - lrs[k]
                if not within:
                    t = thr1 + lrs[k]
                    if s2 > t * t:
                        continue
                    t = thr1 + lr[k]
                    if s2 > t * t and not _spheres_within(
                        px, py, pz, first[k], first[k + 1], centres, radius, thr1
                    ):
                        continue
                    within = True
                t = margin + lrs[k]
                if s2 > t * t:
                    continue
                t = margin + lr[k]
                if s2 <= t * t or _spheres_within(
                    px, py, pz, first[k], first[k + 1], centres, radius, margin
                ):
                    robot[i] = True
                    last = k
                    break
            if within and not robot[i] and eta >= margin:
                near[i] = True
        return robot, near

    @numba.njit(cache=True)
    def back_project_crop(z, rays_t, t, near, far, centre, r2, floor_z):  # pragma: no cover
        """Back-projection and workspace crop in one pass over the pixels.

        Returns the points of the pixels with near ≤ z ≤ far (N, 3), their pixel indices,
        the indices (into the points) of those inside the ball ‖p − centre‖² ≤ r² with
        z ≥ floor_z, those points (K, 3), and the invalid and zero pixel counts.
        """
        n = z.shape[0]
        cx, cy, cz = centre[0], centre[1], centre[2]
        # first pass: the counts (the outputs are then allocated at their exact sizes)
        k = 0
        kin = 0
        n_zero = 0
        n_invalid = 0
        for i in range(n):
            zi = z[i]
            if zi >= near and zi <= far:
                k += 1
                dx = rays_t[0, i] * zi + t[0] - cx
                dy = rays_t[1, i] * zi + t[1] - cy
                w = rays_t[2, i] * zi + t[2]
                dz = w - cz
                if dx * dx + dy * dy + dz * dz <= r2 and w >= floor_z:
                    kin += 1
            elif zi == 0.0:
                n_zero += 1
            elif not np.isfinite(zi) or zi < 0.0:
                n_invalid += 1
        pts = np.empty((k, 3))
        pix = np.empty(k, dtype=np.int64)
        inside = np.empty(kin, dtype=np.int64)
        p_in = np.empty((kin, 3))
        k = 0
        kin = 0
        for i in range(n):
            zi = z[i]
            if zi >= near and zi <= far:
                x = rays_t[0, i] * zi + t[0]
                y = rays_t[1, i] * zi + t[1]
                w = rays_t[2, i] * zi + t[2]
                pts[k, 0] = x
                pts[k, 1] = y
                pts[k, 2] = w
                pix[k] = i
                dx, dy, dz = x - cx, y - cy, w - cz
                if dx * dx + dy * dy + dz * dz <= r2 and w >= floor_z:
                    inside[kin] = k
                    p_in[kin, 0] = x
                    p_in[kin, 1] = y
                    p_in[kin, 2] = w
                    kin += 1
                k += 1
        return pts, pix, inside, p_in, n_invalid, n_zero

    @numba.njit(cache=True)
    def _find(parent, x):  # pragma: no cover - compiled
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    @numba.njit(cache=True)
    def voxel_components(ijk, dims):  # pragma: no cover - compiled
        """Connected components of occupied voxels (26-neighbourhood) on a dense grid.

        ``ijk`` (N, 3) voxel indices ≥ 1 with a free layer around (``dims`` includes it).
        Returns the component of each point, numbered 0.. in order of first appearance.
        """
        n = ijk.shape[0]
        d1, d2 = dims[1], dims[2]
        grid = np.full(dims[0] * d1 * d2, -1, dtype=np.int64)
        vox = np.empty(n, dtype=np.int64)  # voxel of each point
        keys = np.empty(n, dtype=np.int64)  # key of each voxel
        nv = 0
        for i in range(n):
            key = (ijk[i, 0] * d1 + ijk[i, 1]) * d2 + ijk[i, 2]
            v = grid[key]
            if v < 0:
                v = nv
                grid[key] = v
                keys[nv] = key
                nv += 1
            vox[i] = v
        parent = np.arange(nv)
        for v in range(nv):
            key = keys[v]
            for di in range(-1, 2):
                for dj in range(-1, 2):
                    for dk in range(-1, 2):
                        off = (di * d1 + dj) * d2 + dk
                        if off <= 0:
                            continue
                        w = grid[key + off]
                        if w >= 0:
                            ra, rb = _find(parent, v), _find(parent, w)
                            if ra != rb:
                                if ra < rb:
                                    parent[rb] = ra
                                else:
                                    parent[ra] = rb
        comp_of_root = np.full(nv, -1, dtype=np.int64)
        nc = 0
        out = np.empty(n, dtype=np.int64)
        for i in range(n):
            r = _find(parent, vox[i])
            if comp_of_root[r] < 0:
                comp_of_root[r] = nc
                nc += 1
            out[i] = comp_of_root[r]
        return out, nc

    @numba.njit(cache=True)
    def voxel_clusters(points, inv_cell, max_cells):  # pragma: no cover - compiled
        """:func:`voxel_components` of the voxels ⌊(p − min p) / cell⌋ + 1 of ``points``.

        The voxel indices are computed as the numpy path computes them. Returns
        ``(components, count, status)``: status 0 done, 1 a non-finite point, 2 the dense
        grid would exceed ``max_cells`` (nothing computed for 1 and 2).
        """
        n = points.shape[0]
        empty = np.empty(0, dtype=np.int64)
        lo = np.empty(3)
        for j in range(3):
            lo[j] = np.inf
        for i in range(n):
            for j in range(3):
                v = points[i, j]
                if not np.isfinite(v):
                    return empty, 0, 1
                if v < lo[j]:
                    lo[j] = v
        ijk = np.empty((n, 3), dtype=np.int64)
        dims = np.zeros(3, dtype=np.int64)
        for i in range(n):
            for j in range(3):
                c = np.int64((points[i, j] - lo[j]) * inv_cell) + 1
                ijk[i, j] = c
                if c + 2 > dims[j]:
                    dims[j] = c + 2
        if dims[0] * dims[1] * dims[2] > max_cells:
            return empty, 0, 2
        comp, nc = voxel_components(ijk, dims)
        return comp, nc, 0

else:  # pragma: no cover
    voxel_components = None
    ball_indices = classify_units = back_project_crop = voxel_clusters = None
    empty_box = grow_box = None
