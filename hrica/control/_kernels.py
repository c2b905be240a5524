r"""The compiled path (Numba) of :meth:`hrica.control.KinematicController.step`.

The definition of the step is :meth:`~hrica.control.KinematicController.step_reference`, the
composition of the public formulas; :func:`step_kernel` evaluates the same formulas in one
compiled call (the tests check both agree to rounding), for J (6, n) and θ strictly inside
its limits:

- e_p = p_d − p (eq 10); the quaternion q of R (the algorithm of Eigen's
  ``Quaternion(Matrix3)``, which ``pin.Quaternion`` uses, so the same numbers),
  e_q = q ∗ q_d⁻¹ with e_qs ≥ 0; v_p = K_p e_p + ṗ_d + f_r (eqs 11, 22) and
  v_o = −K_o e_qv + ω_d (eq 13), as :mod:`~hrica.control.laws`;
- W_ii = 1 + |∂H/∂θ_i| (eqs 8–9), with c_i = (θ_max − θ_min)²/4, d⁺ = θ − θ_max,
  d⁻ = θ − θ_min: ∂H/∂θ_i = c_i (d⁺ + d⁻)/(d⁺ d⁻)², as :func:`joint_limit_weights`;
- σ_min² = λ_min(J W⁻¹ Jᵀ) (Jacobi rotations; the definition uses LAPACK's ``dsyev``: equal
  to rounding), λ² = (1 − (σ_min/ε)²) λ_max² below ε, and J_w^† = Xᵀ with
  (J W⁻¹ Jᵀ + λ² I) X = J W⁻¹ (Cholesky), as :func:`damped_weighted_pseudo_inverse`;
- u_task = J_w^† v_c, u_null = α (μ − J_w^† J μ) with μ = W⁻¹ σ (eq 14), as
  :func:`null_space_term`;
- the velocity scaling and position bounds of :func:`limit_command`.

``step_kernel(J, q, H, reference, f_r, sigma, limits, gains, buf, clipped)``: J (6, n),
θ (n,), H the end-effector placement (4, 4), the reference as a plain tuple (p_d, ṗ_d, q_d,
ω_d), f_r (3,) or (0,) for none, σ (n,) or (0,) for none, the joint limits (6, n) of
:func:`kernel_limits` (rows :data:`LIMIT_ROWS`), the :data:`GAINS` (6,); the outputs go into
``buf`` (:func:`buffer_views`) and ``clipped`` (n,). It returns a status instead of raising:
0 done, 1 a joint is not strictly inside its limits, 2 the decomposition failed (J W⁻¹ Jᵀ not
positive definite after damping), 3 a non-finite reference or ‖q_d‖ ≠ 1 beyond 10⁻⁶; the
caller then takes the general path (which raises for 3). Numba is optional (extra
``hrica[fast]``); :mod:`hrica.fast` switches this path. The kernel is compiled once and cached
on disk.
"""

from __future__ import annotations

import math

import numpy as np

try:  # the import probe: numba is optional
    import numba
except ImportError:  # pragma: no cover - exercised where numba is absent
    numba = None

__all__ = ["GAINS", "HAVE_KERNEL", "LIMIT_ROWS", "buffer_views", "kernel_limits", "step_kernel"]


#: Rows of the ``limits`` argument of :func:`step_kernel`, each (n,).
LIMIT_ROWS = ("lower", "upper", "c", "lower_m", "upper_m", "vmax")
#: Entries of the ``gains`` argument of :func:`step_kernel`.
GAINS = ("kp", "ko", "dt", "alpha", "epsilon", "lambda_max")


def kernel_limits(
    lower: np.ndarray, upper: np.ndarray, vmax: np.ndarray, margin: float
) -> np.ndarray:
    """The ``limits`` of :func:`step_kernel`, (6, n): θ_min, θ_max [rad], c = (θ_max − θ_min)²/4
    (eq 9), the position bounds θ_min + m, θ_max − m [rad] and the velocity limits [rad/s]."""
    return np.stack(
        (lower, upper, (upper - lower) ** 2 / 4.0, lower + margin, upper - margin, vmax)
    )


def buffer_views(buf: np.ndarray, n: int) -> tuple[np.ndarray, ...]:
    """The outputs in the one buffer of a step, shape (4 n + 16,), as views.

    ``(w, u_task, u_null, u, v_c, e_p, e_q, scalars)``: shapes (n,) ×4, (6,), (3,), (4,) and
    (3,) = [scale, λ², σ_min].
    """
    m = 4 * n
    return (
        buf[0:n], buf[n : 2 * n], buf[2 * n : 3 * n], buf[3 * n : m],
        buf[m : m + 6], buf[m + 6 : m + 9], buf[m + 9 : m + 13], buf[m + 13 : m + 16],
    )  # fmt: skip


step_kernel = None

if numba is not None:
    _views = numba.njit(cache=True)(buffer_views)

    @numba.njit(cache=True)
    def _weights(q, lower, upper, c, w):  # pragma: no cover - compiled
        """W_ii = 1 + |∂H/∂θ_i| (eqs 8–9); False if a joint is not strictly inside."""
        for i in range(q.shape[0]):
            dh = q[i] - upper[i]
            dl = q[i] - lower[i]
            p = dh * dl
            if not p < 0.0:
                return False
            w[i] = 1.0 + abs(c[i] * (dh + dl) / (p * p))
        return True

    @numba.njit(cache=True)
    def _eigenvalues(A):  # pragma: no cover - compiled
        """The eigenvalues of the symmetric A (m, m), by cyclic Jacobi rotations (Rutishauser's
        form): for m = 6 a few sweeps, without LAPACK's set-up for a 6×6 matrix; accurate to
        rounding (relative to ‖A‖; for a positive definite A even relative to each
        eigenvalue). Unsorted; NaN entries come back as NaN."""
        m = A.shape[0]
        a = A.copy()
        for _ in range(60):
            off = 0.0
            scale = 0.0
            for p in range(m):
                scale += a[p, p] * a[p, p]
                for q in range(p + 1, m):
                    off += a[p, q] * a[p, q]
            if not off > 1e-36 * scale:  # converged (or not finite)
                break
            for p in range(m - 1):
                for q in range(p + 1, m):
                    apq = a[p, q]
                    app, aqq = a[p, p], a[q, q]
                    # below 1e-17 of both diagonals a rotation changes nothing but rounding
                    # (an eigenvalue moves by ≤ |a_pq|): set to zero (Rutishauser's threshold)
                    big = abs(apq) * 1e17
                    if big < abs(app) and big < abs(aqq):
                        a[p, q] = 0.0
                        a[q, p] = 0.0
                        continue
                    if apq == 0.0:
                        continue
                    theta = (aqq - app) / (2.0 * apq)
                    if abs(theta) > 1e150:
                        t = 0.5 / theta
                    else:
                        t = 1.0 / (abs(theta) + math.sqrt(theta * theta + 1.0))
                        if theta < 0.0:
                            t = -t
                    c = 1.0 / math.sqrt(t * t + 1.0)
                    s = t * c
                    a[p, p] = app - t * apq
                    a[q, q] = aqq + t * apq
                    a[p, q] = 0.0
                    a[q, p] = 0.0
                    for r in range(m):
                        if r != p and r != q:
                            arp, arq = a[r, p], a[r, q]
                            x = c * arp - s * arq
                            y = s * arp + c * arq
                            a[r, p] = x
                            a[p, r] = x
                            a[r, q] = y
                            a[q, r] = y
        lam = np.empty(m)
        for p in range(m):
            lam[p] = a[p, p]
        return lam

    @numba.njit(cache=True)
    def _pseudo_inverse(J, w, epsilon, lambda_max, out):  # pragma: no cover - compiled
        """X = J_w^†ᵀ, (m, n), by Cholesky of J W⁻¹ Jᵀ + λ² I; None if not positive definite."""
        m, n = J.shape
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
        lam = _eigenvalues(A)
        lam_min = math.inf
        for j in range(m):
            if not math.isfinite(lam[j]):
                return None
            lam_min = min(lam_min, lam[j])
        sigma_min = math.sqrt(max(lam_min, 0.0))
        lam2 = 0.0
        if sigma_min < epsilon:
            lam2 = (1.0 - (sigma_min / epsilon) ** 2) * lambda_max**2
        if not lam_min + lam2 > 0.0:
            return None
        for r in range(m):
            A[r, r] += lam2
        # Cholesky A = L Lᵀ (lower)
        L = np.zeros((m, m))
        for j in range(m):
            d = A[j, j]
            for i in range(j):
                d -= L[j, i] * L[j, i]
            if not d > 0.0:
                return None
            L[j, j] = math.sqrt(d)
            for r in range(j + 1, m):
                s = A[r, j]
                for i in range(j):
                    s -= L[r, i] * L[j, i]
                L[r, j] = s / L[j, j]
        # X = A⁻¹ J W⁻¹: L Y = JWi, Lᵀ X = Y (column by column)
        X = np.empty((m, n))
        for i in range(n):
            for r in range(m):
                s = JWi[r, i]
                for j in range(r):
                    s -= L[r, j] * X[j, i]
                X[r, i] = s / L[r, r]
            for r in range(m - 1, -1, -1):
                s = X[r, i]
                for j in range(r + 1, m):
                    s -= L[j, r] * X[j, i]
                X[r, i] = s / L[r, r]
        out[1] = lam2
        out[2] = sigma_min
        return X

    @numba.njit(cache=True)
    def _limit(q, lower_m, upper_m, vmax, dt, u, clipped):  # pragma: no cover - compiled
        """limit_command in place: uniform scaling into vmax, then the position bounds."""
        n = q.shape[0]
        excess = 0.0
        finite = True
        for i in range(n):
            a = abs(u[i])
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
            top = max(0.0, (upper_m[i] - q[i]) / dt)
            bottom = min(0.0, (lower_m[i] - q[i]) / dt)
            clipped[i] = x > top or x < bottom
            u[i] = top if x > top else (bottom if x < bottom else x)
        return scale

    @numba.njit(cache=True)
    def _quaternion(H):  # pragma: no cover - compiled
        """The unit quaternion (w, x, y, z) of R = H[:3, :3] (Eigen's ``Quaternion(Matrix3)``)."""
        t = H[0, 0] + H[1, 1] + H[2, 2]
        if t > 0.0:
            t = math.sqrt(t + 1.0)
            s = 0.5 / t
            return (
                0.5 * t, (H[2, 1] - H[1, 2]) * s, (H[0, 2] - H[2, 0]) * s, (H[1, 0] - H[0, 1]) * s
            )  # fmt: skip
        i = 0
        if H[1, 1] > H[0, 0]:
            i = 1
        if H[2, 2] > H[i, i]:
            i = 2
        j = (i + 1) % 3
        k = (j + 1) % 3
        v = np.zeros(3)
        t = math.sqrt(H[i, i] - H[j, j] - H[k, k] + 1.0)
        v[i] = 0.5 * t
        t = 0.5 / t
        v[j] = (H[j, i] + H[i, j]) * t
        v[k] = (H[k, i] + H[i, k]) * t
        return (H[k, j] - H[j, k]) * t, v[0], v[1], v[2]

    @numba.njit(cache=True)
    def _step_kernel(J, q, H, ref, f_r, sigma, limits, gains, buf, clipped):  # pragma: no cover
        n = q.shape[0]
        w, u_task, u_null, u, v_c, e_p, e_q, out = _views(buf, n)
        p_d, pdot_d, q_d, omega_d = ref
        lower, upper, c, lower_m, upper_m, vmax = (
            limits[0],
            limits[1],
            limits[2],
            limits[3],
            limits[4],
            limits[5],
        )
        kp, ko, dt, alpha, epsilon, lambda_max = (
            gains[0],
            gains[1],
            gains[2],
            gains[3],
            gains[4],
            gains[5],
        )
        # a finite reference with a unit q_d (± 10⁻⁶), as _check_reference
        acc = 0.0
        for i in range(3):
            acc += p_d[i] + pdot_d[i] + omega_d[i]
        b0, b1, b2, b3 = q_d[0], q_d[1], q_d[2], q_d[3]
        norm = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2 + b3 * b3)
        if not (math.isfinite(acc) and abs(norm - 1.0) <= 1e-6):
            return 3
        # e_q = q ∗ q_d⁻¹ (§III-C), e_qs ≥ 0
        a0, a1, a2, a3 = _quaternion(H)
        b1, b2, b3 = -b1, -b2, -b3
        e0 = a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3
        e1 = a0 * b1 + b0 * a1 + a2 * b3 - a3 * b2
        e2 = a0 * b2 + b0 * a2 + a3 * b1 - a1 * b3
        e3 = a0 * b3 + b0 * a3 + a1 * b2 - a2 * b1
        if e0 < 0:
            e0, e1, e2, e3 = -e0, -e1, -e2, -e3
        e_q[0], e_q[1], e_q[2], e_q[3] = e0, e1, e2, e3
        # e_p = p_d − p (eq 10), v_p = K_p e_p + ṗ_d (+ f_r) (eqs 11, 22), v_o = −K_o e_qv + ω_d
        for i in range(3):
            e_p[i] = p_d[i] - H[i, 3]
            v_c[i] = kp * e_p[i] + pdot_d[i]
            if f_r.shape[0]:
                v_c[i] = v_c[i] + f_r[i]
            v_c[3 + i] = -ko * e_q[1 + i] + omega_d[i]
        if not _weights(q, lower, upper, c, w):
            return 1
        X = _pseudo_inverse(J, w, epsilon, lambda_max, out)
        if X is None:
            return 2
        m = J.shape[0]
        # u_task = J_w^† v_c; u_null = α (μ − J_w^† J μ), μ = W⁻¹ σ (eq 14)
        for i in range(n):
            acc = 0.0
            for r in range(m):
                acc += X[r, i] * v_c[r]
            u_task[i] = acc
            u_null[i] = 0.0
        if sigma.shape[0]:
            mu = sigma / w
            t = np.zeros(m)
            for r in range(m):
                for i in range(n):
                    t[r] += J[r, i] * mu[i]
            for i in range(n):
                acc = 0.0
                for r in range(m):
                    acc += X[r, i] * t[r]
                u_null[i] = alpha * (mu[i] - acc)
        for i in range(n):
            u[i] = u_task[i] + u_null[i]
        out[0] = _limit(q, lower_m, upper_m, vmax, dt, u, clipped)
        return 0

    step_kernel = _step_kernel

#: True when the compiled kernel is available (Numba installed); :func:`hrica.fast.enabled`
#: says whether it runs.
HAVE_KERNEL = step_kernel is not None
