"""Compiled kernels (Numba) of the occlusion shadows (:mod:`hrica.perception.shadow`).

Switched with the perception's kernels (:func:`~hrica.perception.compiled_kernels`); the numpy
paths of :mod:`~hrica.perception.shadow` and :mod:`~hrica.perception.fusion` compute the same
cells and the tests check that both agree.
"""

from __future__ import annotations

import numpy as np

from ._kernels import HAVE_NUMBA

__all__ = [
    "boundary_kernel",
    "clearance_lower_bound",
    "depth_free_kernel",
    "traverse_kernel",
]

if HAVE_NUMBA:
    import numba

    from ._kernels import _seg_dist2, classify_units, empty_box, grow_box

    @numba.njit(cache=True, inline="always")
    def _unit_distance(px, py, pz, la, lu, linv, lrs, k):  # pragma: no cover - compiled
        """‖p − segment_k‖ − r_k: the distance of p to unit k's capsule (< 0 inside)."""
        s2 = _seg_dist2(
            px, py, pz, la[k, 0], la[k, 1], la[k, 2], lu[k, 0], lu[k, 1], lu[k, 2], linv[k]
        )
        return np.sqrt(s2) - lrs[k]

    @numba.njit(cache=True)
    def _reach_distance(px, py, pz, la, lu, linv, lrs, reach, hint):  # pragma: no cover
        """min_k (‖p − segment_k‖ − r_k) when it exceeds ``reach``; else some value ≤ reach
        (the first unit within reach ends the search, unit ``hint`` first). Returns the value
        and the unit that ended it (or ``hint``)."""
        m = la.shape[0]
        best = np.inf
        for jj in range(m):
            k = hint if jj == 0 else (jj - 1 if jj - 1 < hint else jj)
            d = _unit_distance(px, py, pz, la, lu, linv, lrs, k)
            if d <= reach:
                return d, k
            best = min(best, d)
        return best, hint

    @numba.njit(cache=True, inline="always")
    def _mark(stamp, keys, labels, m, key, tag):  # pragma: no cover - compiled
        """Record cell ``key`` for label tag − 1 unless it already is; returns the count."""
        if stamp[key] == tag:
            return m
        stamp[key] = tag
        keys[m] = key
        labels[m] = tag - 1
        return m + 1

    @numba.njit(cache=True)
    def traverse_kernel(
        points,
        labels,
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
        lr,
        s_centres,
        s_radius,
        first,
        margin,
        limit,
    ):  # pragma: no cover - compiled
        """Grid cells k = ⌊x · inv⌋ of the shadow segments p + t û, t ∈ [t₀, t₁), distinct
        per label (``labels`` (N,) non-decreasing: the cluster of each point).

        û = (p − origin)/‖p − origin‖ and L = min(depth, exit from the ball, floor) as in
        :func:`hrica.perception.shadow.shadow_lengths`, t₁ = min(L, stop, L + reach − c(e))
        with c(e) the distance of the end e = p + L û to the capsules (la, lu, linv, lrs;
        none: no such bound) — the segment cannot come within ``reach`` of them after t₁
        (1-Lipschitz).

        The walk goes slab by slab along the ray's major axis a (|û_a| ≥ |û_b|, |û_c|): in
        one slab [k·res, (k+1)·res) of a the segment moves by at most one cell side along b
        and along c, so its cells there are those of its two ends in the slab and, when both
        b and c change, the one it crosses first — the cells a 3-D DDA (Amanatides & Woo)
        visits, found without its data-dependent choice of the next axis at every step.
        Returns ``(cells, labels, ok)``: cells (M, 3) in label order and their labels;
        ``ok`` False (empty) when the dense grid of the segments' box would exceed
        ``max_cells`` cells.

        Unless ``limit`` is NaN, (la, lu, linv, lr, lrs, s_centres, s_radius, first) are the
        body filter's units (:func:`~hrica.perception._kernels.classify_units`) and only the
        cells whose centre it calls near at η = ``limit`` (``margin`` < c ≤ limit) are
        returned (in walk order: the units' bounds carry from cell to neighbouring cell).
        """
        n0 = points.shape[0]
        pts = np.empty((n0, 3))
        dirs = np.empty((n0, 3))
        lengths = np.empty(n0)
        labs = np.empty(n0, dtype=np.int64)
        lo, hi = empty_box()
        hint = 0
        n = 0
        n_slabs = 0  # bound on the slabs of all walks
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
                c_end, hint = _reach_distance(
                    points[i, 0] + length * ux, points[i, 1] + length * uy,
                    points[i, 2] + length * uz, la, lu, linv, lrs, reach, hint,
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
            labs[n] = labels[i]
            k0 = np.int64(np.floor(pts[n, 0] * inv))
            k1 = np.int64(np.floor(pts[n, 1] * inv))
            k2 = np.int64(np.floor(pts[n, 2] * inv))
            grow_box(lo, hi, k0, k1, k2, 1)  # one spare cell against round-off
            e = lengths[n]
            e0 = np.int64(np.floor((pts[n, 0] + e * ux) * inv))
            e1 = np.int64(np.floor((pts[n, 1] + e * uy) * inv))
            e2 = np.int64(np.floor((pts[n, 2] + e * uz) * inv))
            grow_box(lo, hi, e0, e1, e2, 1)
            n_slabs += max(abs(e0 - k0), abs(e1 - k1), abs(e2 - k2)) + 2
            n += 1
        span = hi - lo + 1
        if n == 0 or span[0] * span[1] * span[2] > max_cells:
            return np.empty((0, 3), dtype=np.int64), np.empty(0, dtype=np.int64), n == 0
        # at most three new cells per slab, and each cell once per label
        n_labels = labs[n - 1] - labs[0] + 1
        cap = min(3 * n_slabs, span[0] * span[1] * span[2] * n_labels)
        keys = np.empty(cap, dtype=np.int64)
        out_l = np.empty(cap, dtype=np.int64)
        stamp = np.zeros(span[0] * span[1] * span[2], dtype=np.int32)  # last label + 1 there
        stride = np.array([span[1] * span[2], span[2], 1], dtype=np.int64)
        res = 1.0 / inv
        m = 0
        for i in range(n):
            tag = labs[i] + 1
            u0, u1, u2 = abs(dirs[i, 0]), abs(dirs[i, 1]), abs(dirs[i, 2])
            a = 0 if u0 >= u1 and u0 >= u2 else (1 if u1 >= u2 else 2)
            bx = 1 if a == 0 else 0
            cx = 2 if a != 2 else 1
            # along b and c in cell units: k = ⌊pbi + t·dbi⌋
            pbi, pci = pts[i, bx] * inv, pts[i, cx] * inv
            dbi, dci = dirs[i, bx] * inv, dirs[i, cx] * inv
            sa, sb, sc = stride[a], stride[bx], stride[cx]
            off = lo[a] * sa + lo[bx] * sb + lo[cx] * sc
            length = lengths[i]
            ka = np.int64(np.floor(pts[i, a] * inv))
            kb = np.int64(np.floor(pbi))
            kc = np.int64(np.floor(pci))
            inv_da = 1.0 / dirs[i, a]
            step = 1 if inv_da > 0.0 else -1
            # t of the slab's exit boundary (ka + 1)·res or ka·res, then one slab per t_step
            t_x = ((ka + (1 if step > 0 else 0)) * res - pts[i, a]) * inv_da
            t_step = res * abs(inv_da)
            while True:
                last = not t_x < length
                t_hi = length if last else t_x
                kb1 = np.int64(np.floor(pbi + t_hi * dbi))
                kc1 = np.int64(np.floor(pci + t_hi * dci))
                base = ka * sa - off
                m = _mark(stamp, keys, out_l, m, base + kb * sb + kc * sc, tag)
                if kb1 != kb or kc1 != kc:
                    m = _mark(stamp, keys, out_l, m, base + kb1 * sb + kc1 * sc, tag)
                    if kb1 != kb and kc1 != kc:  # the cell between: the first crossing's
                        if (max(kb, kb1) - pbi) / dbi <= (max(kc, kc1) - pci) / dci:
                            key = base + kb1 * sb + kc * sc
                        else:
                            key = base + kb * sb + kc1 * sc
                        m = _mark(stamp, keys, out_l, m, key, tag)
                if last:
                    break
                ka += step
                t_x += t_step
                kb, kc = kb1, kc1
        cells = np.empty((m, 3), dtype=np.int64)
        for j in range(m):
            rest, cells[j, 2] = divmod(keys[j], span[2])
            cells[j, 0], cells[j, 1] = divmod(rest, span[1])
            for d in range(3):
                cells[j, d] += lo[d]
        if np.isnan(limit):
            return cells, out_l[:m].copy(), True
        near = classify_units((cells + 0.5) * res, la, lu, linv, lr, lrs, s_centres, s_radius,
                              first, margin, limit)[1]  # fmt: skip
        return cells[near], out_l[:m][near], True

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
                v = _unit_distance(px, py, pz, la, lu, linv, lrs, k)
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
            # the pixel of the centre first: it lies in the rectangle and z_d(centre) ≤ the
            # largest corner depth, so a depth there ≤ z_d(centre) + margin already fails
            wx = centres[i, 0] - trans[0]
            wy = centres[i, 1] - trans[1]
            wz = centres[i, 2] - trans[2]
            z = rot[0, 2] * wx + rot[1, 2] * wy + rot[2, 2] * wz
            if z > 0.0:
                u = np.floor(fx * (rot[0, 0] * wx + rot[1, 0] * wy + rot[2, 0] * wz) / z + cx)
                v = np.floor(fy * (rot[0, 1] * wx + rot[1, 1] * wy + rot[2, 1] * wz) / z + cy)
                if 0 <= u < width and 0 <= v < height:
                    if not depth[np.int64(v), np.int64(u)] > z + margin:
                        continue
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
            if not depth[(v0 + v1) // 2, (u0 + u1) // 2] > zmax + margin:
                continue  # the middle pixel first: a hidden cell fails there at once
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
        """Whether each ``query`` cell (M, 3) has a neighbour (of 26) in neither ``occupied``
        (K, 3) nor ``query`` (:func:`hrica.perception.shadow.boundary_cells`), whether it is
        its cell's first row, and the distinct cells of ``occupied`` and the boundary query
        cells in lexicographic order (the octree's, as ``octree_of`` orders them). Returns
        ``(boundary, first, cells, ok)``; ``ok`` False (masks True, no cells) when the dense
        grid of the box would exceed ``max_cells``."""
        m = query.shape[0]
        k = occupied.shape[0]
        mask = np.ones(m, dtype=np.bool_)
        first = np.ones(m, dtype=np.bool_)
        lo, hi = empty_box()
        for i in range(m):  # with one empty layer around every cell
            grow_box(lo, hi, query[i, 0], query[i, 1], query[i, 2], 1)
        for i in range(k):
            grow_box(lo, hi, occupied[i, 0], occupied[i, 1], occupied[i, 2], 1)
        s0, s1, s2 = hi[0] - lo[0] + 1, hi[1] - lo[1] + 1, hi[2] - lo[2] + 1
        if m + k == 0 or s0 * s1 * s2 > max_cells:
            return mask, first, np.empty((0, 3), dtype=np.int64), m + k == 0
        # bit 1 occupied, 2 a query cell, 4 a query cell met, 8 a cell of the result
        grid = np.zeros((s0, s1, s2), dtype=np.uint8)
        keys = np.empty(m + k, dtype=np.int64)
        n = 0
        for i in range(k):
            a, b, c = occupied[i, 0] - lo[0], occupied[i, 1] - lo[1], occupied[i, 2] - lo[2]
            if not grid[a, b, c] & 8:
                keys[n] = (a * s1 + b) * s2 + c
                n += 1
            grid[a, b, c] |= 9
        for i in range(m):
            grid[query[i, 0] - lo[0], query[i, 1] - lo[1], query[i, 2] - lo[2]] |= 2
        for i in range(m):
            a, b, c = query[i, 0] - lo[0], query[i, 1] - lo[1], query[i, 2] - lo[2]
            if grid[a, b, c] & 4:
                first[i] = mask[i] = False
                continue
            grid[a, b, c] |= 4
            full = True
            for da in range(-1, 2):
                for db in range(-1, 2):
                    for dc in range(-1, 2):
                        if grid[a + da, b + db, c + dc] == 0:
                            full = False
                            break
                    if not full:
                        break
                if not full:
                    break
            mask[i] = not full
            if not full and not grid[a, b, c] & 8:
                grid[a, b, c] |= 8
                keys[n] = (a * s1 + b) * s2 + c
                n += 1
        keys = np.sort(keys[:n])
        cells = np.empty((n, 3), dtype=np.int64)
        for i in range(n):
            rest, cells[i, 2] = divmod(keys[i], s2)
            cells[i, 0], cells[i, 1] = divmod(rest, s1)
            cells[i, 0] += lo[0]
            cells[i, 1] += lo[1]
            cells[i, 2] += lo[2]
        return mask, first, cells, True

else:  # pragma: no cover - exercised where numba is absent
    traverse_kernel = depth_free_kernel = clearance_lower_bound = boundary_kernel = None
