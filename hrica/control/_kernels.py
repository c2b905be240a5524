r"""Optional compiled kernel (Numba) for the numerical part of one controller step.

:func:`control_kernel` evaluates, for J (6, n) and θ strictly inside its limits, the same
formulas as :meth:`hrica.control.KinematicController.step_reference`:

- W_ii = 1 + |∂H/∂θ_i| (eqs 8–9), with c_i = (θ_max − θ_min)²/4, d⁺ = θ − θ_max, d⁻ = θ − θ_min:
  ∂H/∂θ_i = c_i (d⁺ + d⁻)/(d⁺ d⁻)²;
- σ_min² = λ_min(J W⁻¹ Jᵀ), λ² = (1 − (σ_min/ε)²) λ_max² below ε, and J_w^† = Xᵀ with
  (J W⁻¹ Jᵀ + λ² I) X = J W⁻¹ (Cholesky), as :func:`damped_weighted_pseudo_inverse`;
- u_task = J_w^† v_c, u_null = α (μ − J_w^† J μ) with μ = W⁻¹ σ (eq 14);
- the velocity scaling and position bounds of :func:`limit_command`.

:func:`step_kernel` adds the errors and laws in front of it, from the end-effector placement
and the reference sample: e_p = p_d − p (eq 10), the quaternion q of R (the algorithm of
Eigen's ``Quaternion(Matrix3)``, which ``pin.Quaternion`` uses, so the same numbers),
e_q = q ∗ q_d⁻¹ with e_qs ≥ 0, v_p = K_p e_p + ṗ_d + f_r (eqs 11, 22) and
v_o = −K_o e_qv + ω_d (eq 13); all outputs go into one buffer (one allocation per step).

They return a status instead of raising: 0 done, 1 a joint is not strictly inside its limits,
2 the decomposition failed (J W⁻¹ Jᵀ not positive definite after damping), 3 (step_kernel) a
non-finite reference or ‖q_d‖ ≠ 1 beyond 10⁻⁶; the caller then takes its general path
(which raises for 3). Numba is optional (extra ``hrica[fast]``); without it, or with the
switch :mod:`hrica.fast` off (``HRICA_FAST=0``), the controller uses its Python path, which
computes the same (the tests check that both agree). The kernel is compiled once and cached
on disk.
"""

from __future__ import annotations

import math

import numpy as np

try:  # the import probe: numba is optional
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = ["HAVE_KERNEL", "control_kernel", "step_kernel"]

control_kernel = None
step_kernel = None

if numba is not None:

    @numba.njit(cache=True)
    def _control_kernel(  # pragma: no cover - compiled
        J, q, v_c, sigma, has_sigma, lo, hi, c, lo_m, hi_m, vmax, dt, alpha, eps, lam_max,
        w, u_task, u_null, u, clipped, out,
    ):  # fmt: skip
        m, n = J.shape
        for i in range(n):
            dh = q[i] - hi[i]
            dl = q[i] - lo[i]
            p = dh * dl
            if not p < 0.0:
                return 1
            w[i] = 1.0 + abs(c[i] * (dh + dl) / (p * p))
        JWi = np.empty((m, n))
        for r in range(m):
            for i in range(n):
                JWi[r, i] = J[r, i] * (1.0 / w[i])
        A = np.empty((m, m))
        for r in range(m):
            for s in range(m):
                acc = 0.0
                for i in range(n):
                    acc += JWi[r, i] * J[s, i]
                A[r, s] = acc
        lam = np.linalg.eigvalsh(A)
        for k in range(m):
            if not math.isfinite(lam[k]):
                return 2
        lam_min = lam[0]
        sigma_min = math.sqrt(max(lam_min, 0.0))
        lam2 = 0.0
        if sigma_min < eps:
            lam2 = (1.0 - (sigma_min / eps) ** 2) * lam_max**2
        if not lam_min + lam2 > 0.0:
            return 2
        for r in range(m):
            A[r, r] += lam2
        # Cholesky A = L Lᵀ (lower), in place
        L = np.zeros((m, m))
        for j in range(m):
            d = A[j, j]
            for k in range(j):
                d -= L[j, k] * L[j, k]
            if not d > 0.0:
                return 2
            L[j, j] = math.sqrt(d)
            for r in range(j + 1, m):
                s = A[r, j]
                for k in range(j):
                    s -= L[r, k] * L[j, k]
                L[r, j] = s / L[j, j]
        # X = A⁻¹ J W⁻¹: L Y = JWi, Lᵀ X = Y (column by column)
        X = np.empty((m, n))
        for i in range(n):
            for r in range(m):
                s = JWi[r, i]
                for k in range(r):
                    s -= L[r, k] * X[k, i]
                X[r, i] = s / L[r, r]
            for r in range(m - 1, -1, -1):
                s = X[r, i]
                for k in range(r + 1, m):
                    s -= L[k, r] * X[k, i]
                X[r, i] = s / L[r, r]
        # u_task = Xᵀ v_c; u_null = α (μ − Xᵀ (J μ)), μ = σ / w
        for i in range(n):
            acc = 0.0
            for r in range(m):
                acc += X[r, i] * v_c[r]
            u_task[i] = acc
        if has_sigma:
            mu = np.empty(n)
            for i in range(n):
                mu[i] = sigma[i] / w[i]
            t = np.zeros(m)
            for r in range(m):
                acc = 0.0
                for i in range(n):
                    acc += J[r, i] * mu[i]
                t[r] = acc
            for i in range(n):
                acc = 0.0
                for r in range(m):
                    acc += X[r, i] * t[r]
                u_null[i] = alpha * (mu[i] - acc)
        else:
            for i in range(n):
                u_null[i] = 0.0
        # limit_command: uniform scaling into the velocity limits, then the position bounds
        excess = 0.0
        finite = True
        for i in range(n):
            x = u_task[i] + u_null[i]
            u[i] = x
            a = abs(x)
            if not a < np.inf:
                finite = False
            elif a / vmax[i] > excess:
                excess = a / vmax[i]
        if not finite:
            for i in range(n):
                u[i] = 0.0
            excess = 0.0
        scale = 1.0 / excess if excess > 1.0 else 1.0
        for i in range(n):
            x = min(max(u[i] * scale, -vmax[i]), vmax[i]) if scale < 1.0 else u[i]
            top = max(0.0, (hi_m[i] - q[i]) / dt)
            bottom = min(0.0, (lo_m[i] - q[i]) / dt)
            if x > top:
                u[i] = top
                clipped[i] = True
            elif x < bottom:
                u[i] = bottom
                clipped[i] = True
            else:
                u[i] = x
                clipped[i] = False
        out[0] = scale
        out[1] = lam2
        out[2] = sigma_min
        return 0

    @numba.njit(cache=True)
    def _step_kernel(  # pragma: no cover - compiled
        J, q, H, p_d, pdot_d, q_d, omega_d, f_r, has_fr, sigma, has_sigma, kp, ko,
        lo, hi, c, lo_m, hi_m, vmax, dt, alpha, eps, lam_max, buf, clipped,
    ):  # fmt: skip
        n = q.shape[0]
        # a finite reference with a unit q_d (± 10⁻⁶), as _check_reference
        b0, b1, b2, b3 = q_d[0], q_d[1], q_d[2], q_d[3]
        acc = 0.0
        for i in range(3):
            acc += p_d[i] + pdot_d[i] + omega_d[i]
        norm = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2 + b3 * b3)
        if not (math.isfinite(acc) and abs(norm - 1.0) <= 1e-6):
            return 3
        w = buf[0:n]
        u_task = buf[n : 2 * n]
        u_null = buf[2 * n : 3 * n]
        u = buf[3 * n : 4 * n]
        v_c = buf[4 * n : 4 * n + 6]
        e_p = buf[4 * n + 6 : 4 * n + 9]
        e_q = buf[4 * n + 9 : 4 * n + 13]
        out = buf[4 * n + 13 : 4 * n + 16]
        # the quaternion of R = H[:3, :3] (Eigen's algorithm), [x, y, z, w]
        m00, m01, m02 = H[0, 0], H[0, 1], H[0, 2]
        m10, m11, m12 = H[1, 0], H[1, 1], H[1, 2]
        m20, m21, m22 = H[2, 0], H[2, 1], H[2, 2]
        t = m00 + m11 + m22
        if t > 0.0:
            t = math.sqrt(t + 1.0)
            a0 = 0.5 * t
            t = 0.5 / t
            a1 = (m21 - m12) * t
            a2 = (m02 - m20) * t
            a3 = (m10 - m01) * t
        else:
            i = 0
            if m11 > m00:
                i = 1
            if m22 > (m00 if i == 0 else m11):
                i = 2
            qv = np.zeros(3)
            j = (i + 1) % 3
            k = (j + 1) % 3
            t = math.sqrt(H[i, i] - H[j, j] - H[k, k] + 1.0)
            qv[i] = 0.5 * t
            t = 0.5 / t
            a0 = (H[k, j] - H[j, k]) * t
            qv[j] = (H[j, i] + H[i, j]) * t
            qv[k] = (H[k, i] + H[i, k]) * t
            a1, a2, a3 = qv[0], qv[1], qv[2]
        # e_q = q ∗ q_d⁻¹ (§III-C), e_qs ≥ 0
        b1, b2, b3 = -b1, -b2, -b3
        e0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
        e1 = a0 * b1 + b0 * a1 + a2 * b3 - a3 * b2
        e2 = a0 * b2 + b0 * a2 + a3 * b1 - a1 * b3
        e3 = a0 * b3 + b0 * a3 + a1 * b2 - a2 * b1
        if e0 < 0:
            e0, e1, e2, e3 = -e0, -e1, -e2, -e3
        e_q[0], e_q[1], e_q[2], e_q[3] = e0, e1, e2, e3
        for i in range(3):
            e_p[i] = p_d[i] - H[i, 3]
            v = kp * e_p[i] + pdot_d[i]
            if has_fr:
                v = v + f_r[i]
            v_c[i] = v
        v_c[3] = -ko * e1 + omega_d[0]
        v_c[4] = -ko * e2 + omega_d[1]
        v_c[5] = -ko * e3 + omega_d[2]
        return _control_kernel(
            J, q, v_c, sigma, has_sigma, lo, hi, c, lo_m, hi_m, vmax, dt, alpha, eps, lam_max,
            w, u_task, u_null, u, clipped, out,
        )  # fmt: skip

    control_kernel = _control_kernel
    step_kernel = _step_kernel

#: True when the compiled kernel is available (Numba installed); :func:`hrica.fast.enabled`
#: says whether it runs.
HAVE_KERNEL = step_kernel is not None
