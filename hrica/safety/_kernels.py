r"""Compiled paths (Numba) of the safety layer's small formulas (SSM, evasion rows, layer).

Each kernel evaluates, in one compiled loop, the numpy (or plain Python) definition of the
same name: in :mod:`hrica.safety.ssm` (``pair_speeds``, ``allowed_scales``, ``allowed_speed``,
``protective_distances``, ``pair_terms``, ``pair_table``, ``admissible``,
``verified_candidate``, ``qp_bounds``, ``report``, ``stop_time``), :mod:`hrica.safety.evasion`
(``self_pairs_near``) and :mod:`hrica.safety.layer` (``in_box``, ``within_limits``): the same
IEEE operations in the same order, so the same numbers bit for bit (tested;
``verified_candidate``'s matrix product to 1 ulp). The evasion tail (:func:`tail_kernel`:
``EvasionLayer.compute`` after its checks — ``damper_rows``, the joint rows, the box,
``fixtures_clear`` compiled from its own source, the QP and the SSM's check) is one call,
tested equal to the definitions.
:mod:`hrica.fast` switches between both; without Numba the definitions run. A few to a few
tens of pairs per call: one compiled call costs less than the dozen small numpy calls of the
definition.
"""

from __future__ import annotations

import math

import numpy as np

try:  # the import probe: numba is optional
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = ["KERNELS", "tail_kernel"]

#: name → compiled kernel (empty without Numba).
KERNELS: dict = {}
tail_kernel = None  # the evasion tail's builder (below; None without Numba)

if numba is not None:

    @numba.njit(cache=True)
    def pair_speeds(w, n_pairs, free_bound, radii):  # pragma: no cover - compiled
        """v_r of every pair from w = stack u (see ``ssm.pair_speeds``)."""
        v = np.empty(n_pairs)
        f = radii.shape[0]
        bound = np.empty(f)
        for j in range(f):
            o = n_pairs + 9 * j
            n0 = math.sqrt(w[o] * w[o] + w[o + 1] * w[o + 1] + w[o + 2] * w[o + 2])
            n1 = math.sqrt(w[o + 3] * w[o + 3] + w[o + 4] * w[o + 4] + w[o + 5] * w[o + 5])
            n2 = math.sqrt(w[o + 6] * w[o + 6] + w[o + 7] * w[o + 7] + w[o + 8] * w[o + 8])
            bound[j] = (n1 if n1 > n0 else n0) + n2 * radii[j]
        for i in range(n_pairs):
            j = free_bound[i]
            v[i] = -w[i] if j < 0 else bound[j]
        return v

    @numba.njit(cache=True)
    def allowed_scales(a0, v_h, v, tau, t_r):  # pragma: no cover - compiled
        """s* of every pair (see ``ssm.allowed_scales``)."""
        out = np.empty(a0.shape[0])
        for i in range(a0.shape[0]):
            a, vh, x = a0[i], v_h[i], v[i]
            if not x > 0:
                out[i] = math.inf
            elif a >= 0:
                out[i] = 0.0
            else:
                a2 = 0.5 * x * tau
                a1 = vh * tau + x * t_r
                disc = a1 * a1 - 4.0 * a2 * a
                den = a1 + math.sqrt(0.0 if disc < 0.0 else disc)
                out[i] = -2.0 * a / den if den > 0 else math.inf
        return out

    @numba.njit(cache=True)
    def allowed_speed(sep, v_h, margin, t_stop, t_r):  # pragma: no cover - compiled
        """v_a(T) of every pair (see ``ssm.allowed_speed``)."""
        t = t_r + t_stop
        den = t_r + 0.5 * t_stop
        out = np.empty(sep.shape[0])
        for i in range(sep.shape[0]):
            x = sep[i] - v_h[i] * t - margin[i]
            if den <= 0:
                out[i] = math.inf if x >= 0 else 0.0
            else:
                x = x / den
                out[i] = 0.0 if x < 0.0 else x
        return out

    @numba.njit(cache=True)
    def protective_distances(v_h, margin, v, t_s, t_r):  # pragma: no cover - compiled
        """S_p of every pair (see ``ssm.protective_distances``)."""
        t, k = t_r + t_s, t_r + 0.5 * t_s
        out = np.empty(v.shape[0])
        for i in range(v.shape[0]):
            x = v[i]
            out[i] = v_h[i] * t + (0.0 if x < 0.0 else x) * k + margin[i]
        return out

    KERNELS.update(
        pair_speeds=pair_speeds,
        allowed_scales=allowed_scales,
        allowed_speed=allowed_speed,
        protective_distances=protective_distances,
    )

    @numba.njit(cache=True)
    def pair_terms(D, within, eta_lim, vh_o, margin_o, t_r):  # pragma: no cover - compiled
        """S, v_h, margin, a0 and the free-link slot of every pair (see ``ssm.pair_terms``)."""
        n_l, n_o = D.shape
        P = n_l * n_o
        sep, v_h, margin, a0 = np.empty(P), np.empty(P), np.empty(P), np.empty(P)
        free_bound = np.full(P, -1, dtype=np.intp)
        has_free = np.zeros(n_l, dtype=np.bool_)
        slot = -1
        for i in range(n_l):
            for k in range(n_o):
                if not within[i, k]:
                    has_free[i] = True
            if has_free[i]:
                slot += 1
            for k in range(n_o):
                p = i * n_o + k
                sep[p] = D[i, k] if within[i, k] else eta_lim
                v_h[p] = vh_o[k]
                margin[p] = margin_o[k]
                a0[p] = vh_o[k] * t_r + margin_o[k] - sep[p]
                if not within[i, k]:
                    free_bound[p] = slot
        return sep, v_h, margin, a0, free_bound, has_free

    @numba.njit(cache=True)
    def admissible(v_h, margin, v, t_s, t_r, sep, tol):  # pragma: no cover - compiled
        """Every pair retreats (v_r ≤ tol) or has S ≥ S_p (see ``ssm.admissible``)."""
        t, k = t_r + t_s, t_r + 0.5 * t_s
        for i in range(v.shape[0]):
            x = v[i]
            if x <= tol:
                continue
            if not v_h[i] * t + (0.0 if x < 0.0 else x) * k + margin[i] <= sep[i]:
                return False
        return True

    @numba.njit(cache=True)
    def _tau(u, inv_a):  # pragma: no cover - compiled
        t = 0.0
        for i in range(u.shape[0]):
            x = abs(u[i]) * inv_a[i]
            if x > t:
                t = x
        return t

    @numba.njit(cache=True)
    def verified_candidate(
        u,
        lo,
        cap,
        stack,
        n_pairs,
        free_bound,
        radii,
        free_idx,
        a0_f,
        vh_f,
        inv_a,
        t_r,
        v_h,
        margin,
        sep,
        vmax,
        tol,
    ):  # pragma: no cover - compiled
        """The SSM's QP point clipped, scaled for the free pairs and verified (see
        ``ssm.verified_candidate``)."""
        n = u.shape[0]
        x = np.empty(n)
        for i in range(n):
            x[i] = min(max(u[i], lo[i]), cap[i])
        v = pair_speeds(np.dot(stack, x), n_pairs, free_bound, radii)
        if free_idx.shape[0]:
            vf = np.empty(free_idx.shape[0])
            for j in range(free_idx.shape[0]):
                vf[j] = v[free_idx[j]]
            s = allowed_scales(a0_f, vh_f, vf, _tau(x, inv_a), t_r)
            sigma = s.min()
            if sigma < 1.0:
                k = max(sigma, 0.0) * (1.0 - 1e-9)
                for i in range(n):
                    x[i] = k * x[i]
                v = pair_speeds(np.dot(stack, x), n_pairs, free_bound, radii)
        for i in range(n):
            if not abs(x[i]) <= vmax[i]:
                return x, v, False
        ok = admissible(v_h, margin, v, _tau(x, inv_a), t_r, sep, tol)
        return x, v, ok

    KERNELS.update(
        pair_terms=pair_terms, admissible=admissible, verified_candidate=verified_candidate
    )

    @numba.njit(cache=True)
    def self_pairs_near(P, gi, gj, reach, limit):  # pragma: no cover - compiled
        """Some self pair within the bound (see ``evasion.self_pairs_near``)."""
        for k in range(gi.shape[0]):
            a, b = gi[k], gj[k]
            d0 = P[a, 9] - P[b, 9]
            d1 = P[a, 10] - P[b, 10]
            d2 = P[a, 11] - P[b, 11]
            if math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - reach[k] < limit:
                return True
        return False

    KERNELS.update(self_pairs_near=self_pairs_near)

    @numba.njit(cache=True)
    def pair_table(D, within, eta_lim, vh_o, margin_o, t_r, gradients):  # pragma: no cover
        """:func:`pair_terms` and the split into within and free pairs (see
        ``ssm.pair_table``)."""
        sep, v_h, margin, a0, free_bound, has_free = pair_terms(
            D, within, eta_lim, vh_o, margin_o, t_r
        )
        n_l, n_o = D.shape
        n = gradients.shape[2]
        m = 0
        for i in range(n_l):
            for k in range(n_o):
                if within[i, k]:
                    m += 1
        P = n_l * n_o
        within_idx = np.empty(m, dtype=np.intp)
        free_idx = np.empty(P - m, dtype=np.intp)
        rows = np.empty((m, n))
        sep_w, vh_w, m_w = np.empty(m), np.empty(m), np.empty(m)
        a0_f, vh_f = np.empty(P - m), np.empty(P - m)
        r = 0
        f = 0
        sep_min = math.inf
        for i in range(n_l):
            for k in range(n_o):
                p = i * n_o + k
                if sep[p] < sep_min:
                    sep_min = sep[p]
                if within[i, k]:
                    within_idx[r] = p
                    for j in range(n):
                        rows[r, j] = -gradients[i, k, j]
                    sep_w[r], vh_w[r], m_w[r] = sep[p], v_h[p], margin[p]
                    r += 1
                else:
                    free_idx[f] = p
                    a0_f[f], vh_f[f] = a0[p], v_h[p]
                    f += 1
        return (
            sep,
            v_h,
            margin,
            a0,
            free_bound,
            has_free,
            within_idx,
            rows,
            sep_w,
            vh_w,
            m_w,
            free_idx,
            a0_f,
            vh_f,
            sep_min,
        )

    KERNELS.update(pair_table=pair_table)

    @numba.njit(cache=True)
    def qp_bounds(sep, v_h, margin, t_bound, t_r, vmax, a, tol):  # pragma: no cover
        """b, −c, c of the directional QP (see ``ssm.qp_bounds``)."""
        w = allowed_speed(sep, v_h, margin, t_bound, t_r)
        b = np.empty(w.shape[0])
        for i in range(w.shape[0]):
            x = w[i] - tol
            b[i] = 0.0 if x < 0.0 else x
        n = vmax.shape[0]
        lo = np.empty(n)
        cap = np.empty(n)
        for i in range(n):
            x = a[i] * t_bound
            cap[i] = vmax[i] if vmax[i] < x else x
            lo[i] = -cap[i]
        return b, lo, cap

    @numba.njit(cache=True)
    def report(u, inv_a, sep, v_h, margin, v_r, t_r):  # pragma: no cover - compiled
        """T_s, S_p, the least-slack pair and v_a(T_s) (see ``ssm.report``)."""
        t_s = _tau(u, inv_a)
        protective = protective_distances(v_h, margin, v_r, t_s, t_r)
        j = 0
        best = math.inf
        for i in range(sep.shape[0]):
            x = sep[i] - protective[i]
            if x < best:
                best = x
                j = i
        return t_s, protective, j, allowed_speed(sep, v_h, margin, t_s, t_r)

    KERNELS.update(stop_time=_tau, qp_bounds=qp_bounds, report=report)

    @numba.njit(cache=True)
    def in_box(q, lower, upper):  # pragma: no cover - compiled
        """lower ≤ q ≤ upper for every joint (see ``layer.in_box``)."""
        for i in range(q.shape[0]):
            if q[i] < lower[i] or q[i] > upper[i]:
                return False
        return True

    KERNELS.update(in_box=in_box)

    @numba.njit(cache=True)
    def within_limits(u, q, lower, upper, vmax, dt, margin):  # pragma: no cover - compiled
        """``limit_command`` would return ``u`` unchanged (see ``layer.within_limits``)."""
        for i in range(u.shape[0]):
            x = u[i]
            if not math.isfinite(x) or abs(x) / vmax[i] > 1.0:
                return False
            hi = (upper[i] - margin - q[i]) / dt
            lo = (lower[i] + margin - q[i]) / dt
            if x > (0.0 if hi < 0.0 else hi) or x < (0.0 if lo > 0.0 else lo):
                return False
        return True

    KERNELS.update(within_limits=within_limits)

    from ._daqp import quadprog

    @numba.njit(cache=True)
    def _least_distance(u_bar, C, scale, b, lo, hi, fn, sett):  # pragma: no cover - compiled
        """``ssm._least_distance_solve``: DAQP on the unit rows C (zero rows dropped, their
        b ≥ 0 checked), or (x, False)."""
        n = u_bar.shape[0]
        m = 0
        for r in range(C.shape[0]):
            if scale[r] > 0:
                m += 1
            elif b[r] < 0:
                return np.zeros(n), False
        A = np.empty((m, n))
        bu = np.empty(n + m)
        bl = np.empty(n + m)
        for i in range(n):
            bu[i], bl[i] = hi[i], lo[i]
        k = 0
        for r in range(C.shape[0]):
            if scale[r] > 0:
                for j in range(n):
                    A[k, j] = C[r, j]
                bu[n + k] = b[r] / scale[r]
                bl[n + k] = -1e30
                k += 1
        f = np.empty(n)
        for i in range(n):
            f[i] = -u_bar[i]
        x = np.empty(n)
        lam = np.empty(n + m)
        flag, _ = quadprog(
            fn, sett, np.eye(n), f, A, bu, bl, np.zeros(n + m, dtype=np.int32), x, lam
        )
        if flag != 1 and flag != 2:
            return x, False
        for i in range(n):
            if not math.isfinite(x[i]):
                return x, False
        for i in range(n):
            x[i] = min(max(x[i], lo[i]), hi[i])
        return x, True

    @numba.njit(cache=True)
    def directional(
        u_bar, s_star, tau, fractions, rows, sep_w, vh_w, m_w, stack, n_pairs, free_bound,
        radii, free_idx, a0_f, vh_f, inv_a, t_r, v_h, margin, sep, vmax, decel, tol, fn, sett,
    ):  # fmt: skip # pragma: no cover - compiled
        """The candidates of ``SpeedSeparationMonitor.compute`` after its uniform scale: per
        stop-time bound the QP (``qp_bounds``, DAQP), ``verified_candidate``, the closest
        verified one if closer than s* ū, and its report. Returns (method: 0 uniform,
        1 fallback, 2 directional; u; v_r; T_s; S_p; the least-slack pair; v_a(T_s))."""
        n = u_bar.shape[0]
        uniform = s_star * u_bar
        d = uniform - u_bar
        best_dist = math.sqrt(np.dot(d, d)) * (1.0 - 1e-9)
        found = False
        tried = False
        verified = False
        best_u = uniform
        best_v = np.empty(0)
        m = rows.shape[0]
        scale = np.empty(m)
        C = np.empty((m, n))
        setup = False
        for fraction in fractions:
            t_bound = fraction * tau
            if not t_bound > 0:
                continue
            tried = True
            if found:
                e = np.empty(n)
                for i in range(n):
                    c = min(vmax[i], decel[i] * t_bound)
                    e[i] = u_bar[i] - min(max(u_bar[i], -c), c)
                if math.sqrt(np.dot(e, e)) > best_dist * (1.0 + 1e-9):
                    continue
            if not setup:
                for r in range(m):
                    s = 0.0
                    for j in range(n):
                        s += rows[r, j] * rows[r, j]
                    scale[r] = math.sqrt(s)
                    for j in range(n):
                        C[r, j] = rows[r, j] / scale[r] if scale[r] > 0 else 0.0
                setup = True
            b, lo, cap = qp_bounds(sep_w, vh_w, m_w, t_bound, t_r, vmax, decel, tol)
            x, ok = _least_distance(u_bar, C, scale, b, lo, cap, fn, sett)
            if not ok:
                continue
            x, v, ok = verified_candidate(
                x, lo, cap, stack, n_pairs, free_bound, radii, free_idx, a0_f, vh_f, inv_a,
                t_r, v_h, margin, sep, vmax, tol,
            )  # fmt: skip
            if not ok:
                continue
            verified = True
            d = x - u_bar
            dist = math.sqrt(np.dot(d, d))
            if dist < best_dist:
                best_u, best_v, best_dist, found = x, v, dist, True
        if found:
            method = 2
        else:
            method = 1 if tried and not verified else 0
            best_v = pair_speeds(np.dot(stack, best_u), n_pairs, free_bound, radii)
        t_s, protective, j, a_s = report(best_u, inv_a, sep, v_h, margin, best_v, t_r)
        return method, best_u, best_v, t_s, protective, j, a_s

    KERNELS.update(directional=directional)

    @numba.njit(cache=True)
    def _daqp_box(H, f, A, b, lower, upper, fn, sett):  # pragma: no cover - compiled
        """``qp.WeightedProjection._solve``: (x, flag, iterations)."""
        n, m = lower.shape[0], b.shape[0]
        bu = np.empty(n + m)
        bl = np.empty(n + m)
        for i in range(n):
            bu[i], bl[i] = upper[i], lower[i]
        for r in range(m):
            bu[n + r], bl[n + r] = b[r], -1e30
        x = np.empty(n)
        lam = np.empty(n + m)
        flag, it = quadprog(fn, sett, H, f, A, bu, bl, np.zeros(n + m, dtype=np.int32), x, lam)
        return x, flag, it

    @numba.njit(cache=True)
    def projection(H, weights, u_bar, A, b, lower, upper, soft, fn, sett, active_tol):
        """``qp.WeightedProjection.solve`` (the bisection on λ included): returns (x, status:
        0 optimal, 1 relaxed, 2 failed, slack, active, iterations, λ*, b_λ)."""  # pragma: no cover
        n, m = u_bar.shape[0], b.shape[0]
        f = np.empty(n)
        for i in range(n):
            f[i] = -weights[i] * u_bar[i]
        x, flag, it = _daqp_box(H, f, A, b, lower, upper, fn, sett)
        status, lam = 0, 0.0
        bound = b
        if flag != 1 and flag != 2 and m:
            need = np.zeros(m)
            some = False
            for r in range(m):
                if soft[r] and b[r] < 0.0:
                    need[r] = -b[r]
                    some = True
            if some:
                x, flag, it2 = _daqp_box(H, f, A, b + need, lower, upper, fn, sett)
                lo_l, hi_l = 0.0, 1.0
                for _ in range(6):
                    mid = 0.5 * (lo_l + hi_l)
                    xm, fm, im = _daqp_box(H, f, A, b + mid * need, lower, upper, fn, sett)
                    it2 += im
                    if fm == 1 or fm == 2:
                        x, flag, hi_l = xm, fm, mid
                    else:
                        lo_l = mid
                it += it2
                status, lam = 1, hi_l
                bound = b + hi_l * need
        ok = flag == 1 or flag == 2
        for i in range(n):
            if not math.isfinite(x[i]):
                ok = False
        if ok:
            for i in range(n):
                x[i] = min(max(x[i], lower[i]), upper[i])
        else:
            x = np.zeros(n)
            status = 2
        slack = np.empty(m)
        active = np.empty(m, dtype=np.bool_)
        if m:
            r_ = np.dot(A, x)
            for r in range(m):
                e = r_[r] - b[r]
                slack[r] = e if e > 0.0 else 0.0
                active[r] = abs(r_[r] - bound[r]) <= active_tol
        return x, status, slack, active, it, lam, bound

    KERNELS.update(projection=projection, daqp_box=_daqp_box)

    @numba.njit(cache=True)
    def pair_stack(
        D, within, eta_lim, vh_o, margin_o, t_r, gradients, J, P, geoms, ends, radii, support
    ):  # pragma: no cover - compiled
        """``pair_table`` and the stack of ``SpeedSeparationMonitor._make_pairs``: [∇η of every
        pair; the velocities of the segment ends and ω of each link with a free pair] (P + 9 f,
        n), with the radii (f,) of those links. The end velocities v + ω × x at the world end
        points x (placements ``P`` (n_g, 12), ends (n_l, 2, 3) in the geometry frames) from the
        world joint Jacobian J (6, n) on the link's ``support`` columns: the same norms as the
        LOCAL map of the definition (to rounding)."""
        table = pair_table(D, within, eta_lim, vh_o, margin_o, t_r, gradients)
        has_free = table[5]
        n_l, n_o = D.shape
        n = gradients.shape[2]
        f = 0
        for i in range(n_l):
            if has_free[i]:
                f += 1
        stack = np.empty((n_l * n_o + 9 * f, n))
        for i in range(n_l):
            for k in range(n_o):
                for j in range(n):
                    stack[i * n_o + k, j] = gradients[i, k, j]
        rad = np.empty(f)
        r = n_l * n_o
        s = 0
        for i in range(n_l):
            if not has_free[i]:
                continue
            g = geoms[i]
            rad[s] = radii[i]
            s += 1
            for e in range(2):
                x = np.empty(3)
                for a in range(3):
                    x[a] = (
                        P[g, a] * ends[i, e, 0] + P[g, 3 + a] * ends[i, e, 1]
                        + P[g, 6 + a] * ends[i, e, 2] + P[g, 9 + a]
                    )  # fmt: skip
                for c in range(n):
                    if support[i, c] != 0.0:
                        w0, w1, w2 = J[3, c], J[4, c], J[5, c]
                        stack[r, c] = J[0, c] + (w1 * x[2] - w2 * x[1])
                        stack[r + 1, c] = J[1, c] + (w2 * x[0] - w0 * x[2])
                        stack[r + 2, c] = J[2, c] + (w0 * x[1] - w1 * x[0])
                    else:
                        stack[r, c] = stack[r + 1, c] = stack[r + 2, c] = 0.0
                r += 3
            for c in range(n):
                on = support[i, c] != 0.0
                for a in range(3):
                    stack[r + a, c] = J[3 + a, c] if on else 0.0
            r += 3
        return table, stack, rad

    @numba.njit(cache=True)
    def _pack(table, stack, rad, fout, iout):  # pragma: no cover - compiled
        """:func:`pair_stack`'s result into ``fout``, ``iout`` (see :func:`pair_stack_packed`):
        returns (m, f, S_min)."""
        sep, v_h, margin, a0, free_bound, _, within_idx, rows, sep_w, vh_w, m_w = table[:11]
        free_idx, a0_f, vh_f, sep_min = table[11], table[12], table[13], table[14]
        o = 0
        for a in (sep, v_h, margin, a0):
            fout[o : o + a.shape[0]] = a
            o += a.shape[0]
        m = rows.shape[0]
        fout[o : o + rows.size] = rows.ravel()
        o += rows.size
        for a in (sep_w, vh_w, m_w, a0_f, vh_f):
            fout[o : o + a.shape[0]] = a
            o += a.shape[0]
        fout[o : o + stack.size] = stack.ravel()
        o += stack.size
        fout[o : o + rad.shape[0]] = rad
        k = 0
        for a in (free_bound, within_idx, free_idx):
            iout[k : k + a.shape[0]] = a
            k += a.shape[0]
        return m, rad.shape[0], sep_min

    @numba.njit(cache=True)
    def pair_stack_packed(
        D, within, eta_lim, vh_o, margin_o, t_r, gradients, J, P, geoms, ends, radii, support,
        fout, iout,
    ):  # fmt: skip # pragma: no cover - compiled
        """:func:`pair_stack` written into one float and one int buffer (a returned array
        costs a Python object each): floats sep, v_h, margin, a0 (P each), rows (m n), S, v_h,
        margin of the m within pairs, a0, v_h of the P − m free ones, the stack, the radii;
        ints free_bound, within_idx, free_idx. Returns (m, f, sep_min), f the links with a
        free pair."""
        table, stack, rad = pair_stack(
            D, within, eta_lim, vh_o, margin_o, t_r, gradients, J, P, geoms, ends, radii,
            support,
        )  # fmt: skip
        return _pack(table, stack, rad, fout, iout)

    KERNELS.update(pair_stack=pair_stack, pair_stack_packed=pair_stack_packed)

    @numba.njit(cache=True)
    def uniform(stack, u_bar, n_pairs, free_bound, radii, a0, v_h, tau, t_r):  # pragma: no cover
        """``SpeedSeparationMonitor._uniform``: s* of every pair, the uniform scale and v̄_r."""
        v = pair_speeds(np.dot(stack, u_bar), n_pairs, free_bound, radii)
        allowed = allowed_scales(a0, v_h, v, tau, t_r)
        s = min(1.0, allowed.min()) if allowed.shape[0] else 1.0
        return allowed, max(s, 0.0), v

    @numba.njit(cache=True)
    def admits_within(rows, u, vmax, sep, v_h, margin, inv_a, t_r, tol):  # pragma: no cover
        """``SpeedSeparationMonitor.admits`` with ``free_pairs=False``."""
        for i in range(u.shape[0]):
            if not abs(u[i]) <= vmax[i]:
                return False
        return admissible(v_h, margin, np.dot(rows, u), _tau(u, inv_a), t_r, sep, tol)

    KERNELS.update(admits_within=admits_within)

    @numba.njit(cache=True)
    def ssm_cycle(
        D, within, eta_lim, vh_o, margin_o, t_r, gradients, J, P, geoms, ends, radii, support,
        fout, iout, u_bar, fractions, inv_a, vmax, decel, tol, fn, sett,
    ):  # fmt: skip # pragma: no cover - compiled
        """:func:`pair_stack_packed` (the pair table into ``fout``, ``iout``) and the monitor's
        pass on it, in one call: returns (m, f, S_min, the method, u, v_r, s* of every pair,
        the uniform scale, then :func:`report`)."""
        table, stack, rad = pair_stack(
            D, within, eta_lim, vh_o, margin_o, t_r, gradients, J, P, geoms, ends, radii,
            support,
        )  # fmt: skip
        m, f_l, sep_min = _pack(table, stack, rad, fout, iout)
        sep, v_h, margin, a0, free_bound, _, _, rows, sep_w, vh_w, m_w = table[:11]
        free_idx, a0_f, vh_f = table[11], table[12], table[13]
        # SpeedSeparationMonitor.compute (directional) after its pair table: τ̄, the uniform
        # scale, and below 1 the candidates (method 0 uniform, 1 fallback, 2 directional,
        # 3 nominal)
        P = sep.shape[0]
        tau = _tau(u_bar, inv_a)
        allowed, s, v_bar = uniform(stack, u_bar, P, free_bound, rad, a0, v_h, tau, t_r)
        if s >= 1.0:
            u = u_bar.copy()
            t_s, protective, j, a_s = report(u, inv_a, sep, v_h, margin, v_bar, t_r)
            return m, f_l, sep_min, 3, u, v_bar, allowed, s, t_s, protective, j, a_s
        method, u, v, t_s, protective, j, a_s = directional(
            u_bar, s, tau, fractions, rows, sep_w, vh_w, m_w, stack, P, free_bound, rad,
            free_idx, a0_f, vh_f, inv_a, t_r, v_h, margin, sep, vmax, decel, tol, fn, sett,
        )  # fmt: skip
        return m, f_l, sep_min, method, u, v, allowed, s, t_s, protective, j, a_s

    KERNELS.update(ssm_cycle=ssm_cycle)

    @numba.njit(cache=True)
    def _damper_block(
        D, within, normals, gradients, v_o, cap, mode, clip_cap, di, ds, xi, v_sep, p_link,
        p_obstacle, min_gradient2, A, b, d, W, ii, kk, r,
    ):  # fmt: skip # pragma: no cover - compiled
        """``evasion._drop_flat(evasion.damper_rows(...))``'s rows of one distance set,
        written from row ``r`` of the outputs (``clip_cap``: the cap is max(cap, 0), as the
        layer makes it from the SSM's v_r); returns the next free row."""
        n_l, n_o = D.shape
        n = gradients.shape[2]
        for i in range(n_l):
            for k in range(n_o):
                x = D[i, k]
                if not (within[i, k] and (mode == 1 or x < (ds if mode == 2 else di))):
                    continue
                s = 0.0
                for j in range(n):
                    s += gradients[i, k, j] * gradients[i, k, j]
                if not s >= min_gradient2:
                    continue  # ‖∇η‖ < 10⁻⁶ m/rad: no joint can change this distance
                ii[r], kk[r], d[r] = i, k, x
                for j in range(n):
                    A[r, j] = -gradients[i, k, j]
                for j in range(3):
                    W[r, 0, j] = p_link[i, k, j]
                    W[r, 1, j] = p_obstacle[i, k, j]
                if mode == 2:
                    b[r] = 0.0
                else:  # np.maximum(a, b) is a if a > b else b, np.minimum(a, b) a if a < b
                    bound = math.inf  # else b (b when equal: the sign of a zero kept too)
                    if mode == 1:
                        c = cap[i, k]
                        bound = (c if c > 0.0 else 0.0) if clip_cap else c
                    if x < di:
                        a = (
                            normals[i, k, 0] * v_o[k, 0]
                            + normals[i, k, 1] * v_o[k, 1]
                            + normals[i, k, 2] * v_o[k, 2]
                        )
                        damper = xi * (x - ds) / (di - ds) - (a if a > 0.0 else 0.0)
                        bound = bound if bound < damper else damper
                    if x < ds:
                        bound = bound if bound < -v_sep else -v_sep
                    b[r] = bound
                r += 1
        return r

    def _evasion_tail(
        obs, v_o, cap, fix, v_f, extra, q, limits, par, flags, speed_cap, H, u_bar, fn, sett,
        P, caps, boxes, self_pairs, adm, fout, iout, bout,
    ):  # fmt: skip # pragma: no cover - compiled by tail_kernel()
        """``EvasionLayer.compute`` after its checks, in one call (see ``tail_kernel``)."""
        D, within, normals, gradients, p_link, p_obstacle = obs
        Df, withinf, normalsf, gradientsf, pf_link, pf_obstacle = fix
        Ax, bx, dx, Wx, softx = extra
        mode, clip_cap, stopping, test_fixtures, test_self, check = flags
        lower, upper, vmax, weights = limits[0], limits[1], limits[2], limits[3]
        n = q.shape[0]
        if test_fixtures:
            geoms, half, radius = caps
            box_pose, box_half = boxes
            clear = fixtures_clear(P, geoms, half, radius, box_pose, box_half, par[14])  # noqa: F821
            if not clear:  # (fixtures_clear: compiled and given by tail_kernel)
                return -1, 0, 0, 0, 0, 0, 0.0, False
        if test_self:
            gi, gj, reach = self_pairs
            if self_pairs_near(P, gi, gj, reach, par[15]):
                return -2, 0, 0, 0, 0, 0, 0.0, False
        # the outputs, views of the caller's buffers at fixed offsets (r_max rows each): x (n) |
        # d | A (r_max n) | b | witness (6 r_max) | slack | bound | rate; ii | kk; soft | active
        rmax = bout.shape[0] // 2
        d = fout[n : n + rmax]
        o = n + rmax
        A = fout[o : o + rmax * n].reshape(rmax, n)
        o += rmax * n
        b = fout[o : o + rmax]
        W = fout[o + rmax : o + 7 * rmax].reshape(rmax, 2, 3)
        o += 7 * rmax
        ii, kk = iout[:rmax], iout[rmax:]
        r_o = _damper_block(
            D, within, normals, gradients, v_o, cap, mode, clip_cap, par[0], par[1], par[2],
            par[3], p_link, p_obstacle, par[12], A, b, d, W, ii, kk, 0,
        )  # fmt: skip
        r = _damper_block(
            Df, withinf, normalsf, gradientsf, v_f, Df, 2 if stopping else 0, False, par[4],
            par[5], par[6], par[3], pf_link, pf_obstacle, par[12], A, b, d, W, ii, kk, r_o,
        )  # fmt: skip
        r_f = r - r_o
        r_x = bx.shape[0]  # the self rows, as given
        A[r : r + r_x], b[r : r + r_x], d[r : r + r_x], W[r : r + r_x] = Ax, bx, dx, Wx
        ii[r : r + r_x], kk[r : r + r_x] = -1, -1
        r += r_x
        r_j = 0
        if not stopping:  # joint dampers (EvasionLayer._joint_rows)
            room, safety, xi_q = par[7], par[8], par[9]
            for i in range(n):
                for side in range(2):
                    x = upper[i] - q[i] if side == 0 else q[i] - lower[i]
                    if not x < room:
                        continue
                    A[r] = 0.0
                    A[r, i] = 1.0 if side == 0 else -1.0
                    v = xi_q * (x - safety) / (room - safety)
                    b[r], d[r] = (0.0 if 0.0 > v else v), x
                    W[r] = math.nan
                    ii[r], kk[r] = i, side
                    r += 1
                    r_j += 1
        # the box (EvasionLayer.box; then the speed cap), np.minimum and np.maximum as above
        margin, dt = par[10], par[11]
        lo = np.empty(n)
        hi = np.empty(n)
        for i in range(n):
            x = (lower[i] + margin - q[i]) / dt
            x = 0.0 if 0.0 < x else x
            lo[i] = -vmax[i] if -vmax[i] > x else x
            y = (upper[i] - margin - q[i]) / dt
            y = 0.0 if 0.0 > y else y
            hi[i] = vmax[i] if vmax[i] < y else y
            if speed_cap.shape[0]:
                c = speed_cap[i]
                lo[i] = lo[i] if lo[i] > -c else -c
                hi[i] = hi[i] if hi[i] < c else c
        soft = bout[:r]
        soft[: r_o + r_f] = not stopping
        soft[r_o + r_f : r - r_j] = softx
        soft[r - r_j :] = False
        x, status, slack, active, it, lam, bound = projection(
            H, weights, u_bar, A[:r], b[:r], lo, hi, soft, fn, sett, par[13]
        )
        fout[:n] = x
        fout[o : o + r] = slack
        fout[o + rmax : o + rmax + r] = bound
        if r:
            fout[o + 2 * rmax : o + 2 * rmax + r] = np.dot(A[:r], x)
        bout[rmax : rmax + r] = active
        ok = False
        if check:  # SpeedSeparationMonitor.admits(free_pairs=False) of the command
            rows, sep, v_h, m_w, inv_a, vmax_s, t_r, tol = adm
            ok = admits_within(rows, x, vmax_s, sep, v_h, m_w, inv_a, t_r, tol)
        return r_o, r_f, r_x, r_j, status, it, lam, ok

    def tail_kernel():
        """The compiled :func:`_evasion_tail` (with the compiled exact capsule–box test
        ``evasion.fixtures_clear``), built on first use."""
        if "evasion_tail" not in KERNELS:
            from ..geometry import compiled_closest
            from .evasion import fixtures_clear as f

            jit = numba.njit(cache=True)
            g = dict(globals())
            g["closest_segment_box"] = compiled_closest()["closest_segment_box"]
            KERNELS["fixtures_clear"] = g["fixtures_clear"] = jit(
                type(f)(f.__code__, g, "fixtures_clear")
            )
            f = _evasion_tail
            KERNELS["evasion_tail"] = jit(type(f)(f.__code__, g, "evasion_tail"))
        return KERNELS["evasion_tail"]
