r"""Optional compiled kernel (Numba) for the numerical part of one controller step.

:func:`control_kernel` evaluates, for J (6, n) and θ strictly inside its limits, the same
formulas as :meth:`hrica.control.KinematicController.step_reference`:

- W_ii = 1 + |∂H/∂θ_i| (eqs 8–9), with c_i = (θ_max − θ_min)²/4, d⁺ = θ − θ_max, d⁻ = θ − θ_min:
  ∂H/∂θ_i = c_i (d⁺ + d⁻)/(d⁺ d⁻)²;
- σ_min² = λ_min(J W⁻¹ Jᵀ), λ² = (1 − (σ_min/ε)²) λ_max² below ε, and J_w^† = Xᵀ with
  (J W⁻¹ Jᵀ + λ² I) X = J W⁻¹ (Cholesky), as :func:`damped_weighted_pseudo_inverse`;
- u_task = J_w^† v_c, u_null = α (μ − J_w^† J μ) with μ = W⁻¹ σ (eq 14);
- the velocity scaling and position bounds of :func:`limit_command`.

It returns a status instead of raising: 0 done, 1 a joint is not strictly inside its limits,
2 the decomposition failed (J W⁻¹ Jᵀ not positive definite after damping); the caller then
takes its general path. Numba is optional (extra ``hrica[fast]``); without it, or with
``HRICA_NO_NUMBA=1`` in the environment, the controller uses its Python path, which computes
the same (the tests check that both agree). The kernel is compiled once and cached on disk.
"""

from __future__ import annotations

import math
import os

import numpy as np

try:  # the import probe: numba is optional
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = ["HAVE_KERNEL", "control_kernel"]

control_kernel = None

if numba is not None and not os.environ.get("HRICA_NO_NUMBA"):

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

    control_kernel = _control_kernel

#: True when the compiled kernel is available (Numba installed, not disabled).
HAVE_KERNEL = control_kernel is not None
