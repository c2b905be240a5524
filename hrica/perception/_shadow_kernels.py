"""Compiled kernels (Numba) of the occlusion shadows (:mod:`hrica.perception.shadow`).

Switched with the perception's kernels (:func:`~hrica.perception.compiled_kernels`); the numpy
paths of :mod:`~hrica.perception.shadow` and :mod:`~hrica.perception.fusion` compute the same
cells and the tests check that both agree.
"""

from __future__ import annotations

import numpy as np

from ._kernels import HAVE_NUMBA

__all__ = ["boundary_kernel", "clearance_lower_bound", "depth_free_kernel", "traverse_kernel"]

if HAVE_NUMBA:
    import numba

    @numba.njit(cache=True)
    def _axis(p, u, c, res):  # pragma: no cover - compiled
        """DDA set-up of one axis: step, t of the first boundary, t between boundaries."""
        if u > 0.0:
            return 1, ((c + 1) * res - p) / u, res / u
        if u < 0.0:
            return -1, (c * res - p) / u, -res / u
        return 0, np.inf, np.inf

    @numba.njit(cache=True)
    def _capsules_distance(px, py, pz, la, lu, linv, lrs):  # pragma: no cover - compiled
        """min_k (‖p − segment_k‖ − r_k)."""
        best = np.inf
        for k in range(la.shape[0]):
            wx, wy, wz = px - la[k, 0], py - la[k, 1], pz - la[k, 2]
            s = (wx * lu[k, 0] + wy * lu[k, 1] + wz * lu[k, 2]) * linv[k]
            if s < 0.0:
                s = 0.0
            elif s > 1.0:
                s = 1.0
            ex = wx - s * lu[k, 0]
            ey = wy - s * lu[k, 1]
            ez = wz - s * lu[k, 2]
            best = min(best, np.sqrt(ex * ex + ey * ey + ez * ez) - lrs[k])
        return best

    @numba.njit(cache=True)
    def traverse_kernel(
        points,
        origin,
        depth,
        centre,
        radius,
        floor_z,
        start,
        stop,
        inv,
        max_cells,
        la,
        lu,
        linv,
        lrs,
        reach,
    ):  # pragma: no cover - compiled
        """Distinct grid cells k = ⌊x · inv⌋ of the shadow segments p + t û, t ∈ [t₀, t₁].

        û = (p − origin)/‖p − origin‖ and L = min(depth, exit from the ball, floor) as in
        :func:`hrica.perception.shadow.shadow_lengths`, t₁ = min(L, stop, L + reach − c(e))
        with c(e) the distance of the end e = p + L û to the capsules (la, lu, linv, lrs;
        none: no such bound) — the segment cannot come within ``reach`` of them after t₁
        (1-Lipschitz). A 3-D DDA
        visits every cell a segment passes through, its first cell included. Returns
        ``(cells, ok)``: the cells (M, 3) and ``ok`` False (cells empty) when the dense
        occupancy grid of the segments' box would exceed ``max_cells`` cells.
        """
        n0 = points.shape[0]
        pts = np.empty((n0, 3))
        dirs = np.empty((n0, 3))
        lengths = np.empty(n0)
        n = 0
        for i in range(n0):
            dx = points[i, 0] - origin[0]
            dy = points[i, 1] - origin[1]
            dz = points[i, 2] - origin[2]
            nrm = np.sqrt(dx * dx + dy * dy + dz * dz)
            ux, uy, uz = dx / nrm, dy / nrm, dz / nrm
            wx = points[i, 0] - centre[0]
            wy = points[i, 1] - centre[1]
            wz = points[i, 2] - centre[2]
            b = wx * ux + wy * uy + wz * uz
            c = wx * wx + wy * wy + wz * wz - radius * radius
            length = 0.0
            if c <= 0.0 and points[i, 2] >= floor_z:
                length = min(-b + np.sqrt(max(b * b - c, 0.0)), depth)
                if uz < 0.0:
                    length = min(length, (floor_z - points[i, 2]) / uz)
            if la.shape[0] > 0 and length > 0.0:
                c_end = _capsules_distance(
                    points[i, 0] + length * ux, points[i, 1] + length * uy,
                    points[i, 2] + length * uz, la, lu, linv, lrs,
                )  # fmt: skip
                length = min(length, length + reach - c_end)
            length = min(length, stop[i])
            t0 = start[i]
            if not t0 < length:
                continue
            pts[n, 0] = points[i, 0] + t0 * ux
            pts[n, 1] = points[i, 1] + t0 * uy
            pts[n, 2] = points[i, 2] + t0 * uz
            dirs[n, 0], dirs[n, 1], dirs[n, 2] = ux, uy, uz
            lengths[n] = length - t0
            n += 1
        points = pts
        lo = np.empty(3, dtype=np.int64)
        hi = np.empty(3, dtype=np.int64)
        for j in range(3):
            lo[j] = np.iinfo(np.int64).max
            hi[j] = np.iinfo(np.int64).min
        for i in range(n):
            for j in range(3):
                a = np.int64(np.floor(points[i, j] * inv))
                b = np.int64(np.floor((points[i, j] + lengths[i] * dirs[i, j]) * inv))
                lo[j] = min(lo[j], min(a, b) - 1)  # one spare cell against round-off
                hi[j] = max(hi[j], max(a, b) + 1)
        span = hi - lo + 1
        if n == 0:
            return np.empty((0, 3), dtype=np.int64), True
        if span[0] * span[1] * span[2] > max_cells:
            return np.empty((0, 3), dtype=np.int64), False
        grid = np.zeros(span[0] * span[1] * span[2], dtype=np.bool_)
        s1, s2 = span[1], span[2]
        cap = 1024
        shadow = np.empty((cap, 3), dtype=np.int64)
        n_shadow = 0
        res = 1.0 / inv
        st0, st1, st2 = s1 * s2, s2, 1
        for i in range(n):
            length = lengths[i]
            # scalars, not small arrays: the grid stores could alias them and force reloads
            c0 = np.int64(np.floor(points[i, 0] * inv))
            c1 = np.int64(np.floor(points[i, 1] * inv))
            c2 = np.int64(np.floor(points[i, 2] * inv))
            d0, tm0, td0 = _axis(points[i, 0], dirs[i, 0], c0, res)
            d1, tm1, td1 = _axis(points[i, 1], dirs[i, 1], c1, res)
            d2, tm2, td2 = _axis(points[i, 2], dirs[i, 2], c2, res)
            key = ((c0 - lo[0]) * s1 + (c1 - lo[1])) * s2 + (c2 - lo[2])
            while True:
                if not grid[key]:
                    grid[key] = True
                    if n_shadow == cap:
                        grown = np.empty((2 * cap, 3), dtype=np.int64)
                        grown[:cap] = shadow
                        shadow = grown
                        cap *= 2
                    shadow[n_shadow, 0] = c0
                    shadow[n_shadow, 1] = c1
                    shadow[n_shadow, 2] = c2
                    n_shadow += 1
                if tm0 <= tm1 and tm0 <= tm2:
                    if not tm0 < length:
                        break
                    c0 += d0
                    if c0 < lo[0] or c0 > hi[0]:
                        break
                    tm0 += td0
                    key += d0 * st0
                elif tm1 <= tm2:
                    if not tm1 < length:
                        break
                    c1 += d1
                    if c1 < lo[1] or c1 > hi[1]:
                        break
                    tm1 += td1
                    key += d1 * st1
                else:
                    if not tm2 < length:
                        break
                    c2 += d2
                    if c2 < lo[2] or c2 > hi[2]:
                        break
                    tm2 += td2
                    key += d2 * st2
        return shadow[:n_shadow].copy(), True

    @numba.njit(cache=True)
    def clearance_lower_bound(pts, la, lu, linv, lrs, cap):  # pragma: no cover - compiled
        """min_k (‖p − segment_k‖ − r_s,k) per point where it is ≤ ``cap`` (else a value
        > cap): a lower bound of the body filter's clearance (its elements lie within the
        capsules of the outer radii r_s,k). Each unit's value is 1-Lipschitz; its last value
        minus the step to the next point bounds it there, and units bounded above ``cap`` are
        not measured (consecutive points are mostly image neighbours)."""
        n = pts.shape[0]
        m = la.shape[0]
        out = np.empty(n)
        bound = np.full(m, -np.inf)
        qx = qy = qz = 0.0
        for i in range(n):
            px, py, pz = pts[i, 0], pts[i, 1], pts[i, 2]
            dx, dy, dz = px - qx, py - qy, pz - qz
            step = np.sqrt(dx * dx + dy * dy + dz * dz) + 1e-9
            qx, qy, qz = px, py, pz
            best = np.inf
            for k in range(m):
                bound[k] -= step
                if bound[k] > cap:
                    best = min(best, bound[k])
                    continue
                wx, wy, wz = px - la[k, 0], py - la[k, 1], pz - la[k, 2]
                s = (wx * lu[k, 0] + wy * lu[k, 1] + wz * lu[k, 2]) * linv[k]
                if s < 0.0:
                    s = 0.0
                elif s > 1.0:
                    s = 1.0
                ex = wx - s * lu[k, 0]
                ey = wy - s * lu[k, 1]
                ez = wz - s * lu[k, 2]
                v = np.sqrt(ex * ex + ey * ey + ez * ez) - lrs[k]
                bound[k] = v
                best = min(best, v)
            out[i] = best
        return out

    @numba.njit(cache=True)
    def depth_free_kernel(
        centres, half, rot, trans, fx, fy, cx, cy, near, depth, width, height, margin, pad
    ):  # pragma: no cover - compiled
        """Whether a camera saw each cube (centre, half side ``half``) free; see
        :func:`hrica.perception.fusion.seen_free` (the same test, pixel by pixel)."""
        n = centres.shape[0]
        out = np.zeros(n, dtype=np.bool_)
        for i in range(n):
            zmin = np.inf
            zmax = -np.inf
            umin = np.inf
            umax = -np.inf
            vmin = np.inf
            vmax = -np.inf
            for sx in (-1.0, 1.0):
                for sy in (-1.0, 1.0):
                    for sz in (-1.0, 1.0):
                        wx = centres[i, 0] + sx * half - trans[0]
                        wy = centres[i, 1] + sy * half - trans[1]
                        wz = centres[i, 2] + sz * half - trans[2]
                        x = rot[0, 0] * wx + rot[1, 0] * wy + rot[2, 0] * wz
                        y = rot[0, 1] * wx + rot[1, 1] * wy + rot[2, 1] * wz
                        z = rot[0, 2] * wx + rot[1, 2] * wy + rot[2, 2] * wz
                        zmin = min(zmin, z)
                        zmax = max(zmax, z)
                        if z > 0.0:
                            u = fx * x / z + cx
                            v = fy * y / z + cy
                            umin = min(umin, u)
                            umax = max(umax, u)
                            vmin = min(vmin, v)
                            vmax = max(vmax, v)
            if not zmin > near:
                continue
            u0 = np.int64(np.floor(umin)) - pad
            u1 = np.int64(np.ceil(umax)) + pad
            v0 = np.int64(np.floor(vmin)) - pad
            v1 = np.int64(np.ceil(vmax)) + pad
            if u0 < 0 or v0 < 0 or u1 >= width or v1 >= height:
                continue
            free = True
            for v in range(v0, v1 + 1):
                for u in range(u0, u1 + 1):
                    if not depth[v, u] > zmax + margin:
                        free = False
                        break
                if not free:
                    break
            out[i] = free
        return out

    @numba.njit(cache=True)
    def boundary_kernel(occupied, query, max_cells):  # pragma: no cover - compiled
        """Whether each ``query`` cell (M, 3) has a cell among its 26 neighbours that is
        neither in ``occupied`` (K, 3) nor in ``query`` (see
        :func:`hrica.perception.shadow.boundary_cells`). Returns ``(mask, ok)``; ``ok`` False
        (mask all True) when the dense grid of the cells' box would exceed ``max_cells``."""
        m = query.shape[0]
        mask = np.ones(m, dtype=np.bool_)
        if m == 0:
            return mask, True
        lo = np.empty(3, dtype=np.int64)
        hi = np.empty(3, dtype=np.int64)
        for j in range(3):
            lo[j] = query[0, j]
            hi[j] = query[0, j]
        for i in range(m):
            for j in range(3):
                lo[j] = min(lo[j], query[i, j])
                hi[j] = max(hi[j], query[i, j])
        for j in range(3):  # one empty layer around the query cells
            lo[j] -= 1
            hi[j] += 1
        s0, s1, s2 = hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1
        if s0 * s1 * s2 > max_cells:
            return mask, False
        grid = np.zeros((s0, s1, s2), dtype=np.bool_)
        for i in range(m):
            grid[query[i, 0] - lo[0], query[i, 1] - lo[1], query[i, 2] - lo[2]] = True
        for i in range(occupied.shape[0]):
            a, b, c = occupied[i, 0] - lo[0], occupied[i, 1] - lo[1], occupied[i, 2] - lo[2]
            if 0 <= a < s0 and 0 <= b < s1 and 0 <= c < s2:
                grid[a, b, c] = True
        for i in range(m):
            a, b, c = query[i, 0] - lo[0], query[i, 1] - lo[1], query[i, 2] - lo[2]
            if a == 0 or b == 0 or c == 0 or a == s0 - 1 or b == s1 - 1 or c == s2 - 1:
                continue  # on the grid's rim: cannot happen (the empty layer), keep
            full = True
            for da in range(-1, 2):
                for db in range(-1, 2):
                    for dc in range(-1, 2):
                        if not grid[a + da, b + db, c + dc]:
                            full = False
                            break
                    if not full:
                        break
                if not full:
                    break
            mask[i] = not full
        return mask, True

else:  # pragma: no cover - exercised where numba is absent
    traverse_kernel = depth_free_kernel = clearance_lower_bound = boundary_kernel = None
