"""Optional compiled kernels (Numba) for the per-point loops of the perception pipeline.

Numba is optional: ``pip install numba`` (extra ``hrica[fast]``). Without it every caller
uses its numpy path, which computes the same thing; the tests check that both agree. The
kernels are compiled on first use and cached on disk. ``HRICA_NO_NUMBA=1`` in the
environment starts with them off.
"""

from __future__ import annotations

import os

import numpy as np

try:  # the import probe: numba is optional
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = [
    "HAVE_NUMBA",
    "back_project_kernel",
    "ball_indices",
    "classify_segments",
    "classify_spheres",
    "compiled_kernels",
    "voxel_components",
]

#: True when the compiled kernels are available.
HAVE_NUMBA = numba is not None
_enabled = HAVE_NUMBA and not os.environ.get("HRICA_NO_NUMBA")


def compiled_kernels(enabled: bool | None = None) -> bool:
    """Whether the pipeline uses the compiled kernels; ``enabled`` switches them on or off.

    Switching on without Numba installed keeps them off (the numpy paths compute the same).
    Returns the state after the call.
    """
    global _enabled
    if enabled is not None:
        _enabled = bool(enabled) and HAVE_NUMBA
    return _enabled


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
    def classify_segments(pts, a, u, inv_uu, r, margin, eta):  # pragma: no cover - compiled
        """Robot (c ≤ margin) and near (margin < c ≤ η) masks, c = min_e (‖p − seg_e‖ − r_e).

        Only c ≤ η matters, so c starts at η and an element is measured (one square root)
        only when ‖p − seg_e‖² ≤ (c + r_e)², i.e. when it can lower c.
        """
        n = pts.shape[0]
        m = a.shape[0]
        robot = np.zeros(n, dtype=np.bool_)
        near = np.zeros(n, dtype=np.bool_)
        for i in range(n):
            px, py, pz = pts[i, 0], pts[i, 1], pts[i, 2]
            c = eta
            hit = False
            for e in range(m):
                d2 = _seg_dist2(
                    px, py, pz, a[e, 0], a[e, 1], a[e, 2], u[e, 0], u[e, 1], u[e, 2], inv_uu[e]
                )
                t = c + r[e]
                if d2 <= t * t:
                    d = np.sqrt(d2) - r[e]
                    if d <= c:
                        c = d
                        hit = True
                        if c <= margin:
                            break
            if hit and c <= margin:
                robot[i] = True
            elif hit and c <= eta:
                near[i] = True
        return robot, near

    @numba.njit(cache=True)
    def classify_spheres(
        pts, centres, radius, link_a, link_u, link_inv_uu, link_rs, first, margin, eta
    ):  # pragma: no cover - compiled
        """Robot and near masks for c = min_j (‖p − c_j‖ − r_j).

        The spheres of link l are ``first[l]:first[l + 1]``; they lie inside the capsule of
        radius r_s around the link's segment, so a link with ‖p − seg‖ − r_s > c (c starts
        at η) cannot lower c and is skipped; squared distances avoid square roots.
        """
        n = pts.shape[0]
        robot = np.zeros(n, dtype=np.bool_)
        near = np.zeros(n, dtype=np.bool_)
        for i in range(n):
            px, py, pz = pts[i, 0], pts[i, 1], pts[i, 2]
            c = eta
            hit = False
            for lk in range(link_a.shape[0]):
                d2 = _seg_dist2(
                    px, py, pz, link_a[lk, 0], link_a[lk, 1], link_a[lk, 2],
                    link_u[lk, 0], link_u[lk, 1], link_u[lk, 2], link_inv_uu[lk],
                )  # fmt: skip
                t = c + link_rs[lk]
                if d2 > t * t:
                    continue
                for e in range(first[lk], first[lk + 1]):
                    dx = px - centres[e, 0]
                    dy = py - centres[e, 1]
                    dz = pz - centres[e, 2]
                    s2 = dx * dx + dy * dy + dz * dz
                    t = c + radius[e]
                    if s2 <= t * t:
                        d = np.sqrt(s2) - radius[e]
                        if d <= c:
                            c = d
                            hit = True
                if hit and c <= margin:
                    break
            if hit and c <= margin:
                robot[i] = True
            elif hit and c <= eta:
                near[i] = True
        return robot, near

    @numba.njit(cache=True)
    def back_project_kernel(z, rays_t, t, near, far):  # pragma: no cover - compiled
        """Points of the pixels with near ≤ z ≤ far, their indices and the drop counts."""
        n = z.shape[0]
        idx = np.empty(n, dtype=np.int64)
        k = 0
        n_zero = 0
        n_invalid = 0
        for i in range(n):
            zi = z[i]
            if zi >= near and zi <= far:
                idx[k] = i
                k += 1
            elif zi == 0.0:
                n_zero += 1
            elif not np.isfinite(zi) or zi < 0.0:
                n_invalid += 1
        pts = np.empty((k, 3))
        for j in range(k):
            i = idx[j]
            zi = z[i]
            pts[j, 0] = rays_t[0, i] * zi + t[0]
            pts[j, 1] = rays_t[1, i] * zi + t[1]
            pts[j, 2] = rays_t[2, i] * zi + t[2]
        return pts, idx[:k].copy(), n_invalid, n_zero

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

else:  # pragma: no cover
    classify_segments = classify_spheres = back_project_kernel = voxel_components = None
    ball_indices = None
