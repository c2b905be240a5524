r"""The kinematic controller of the paper (eqs 6–15, 22) as one object."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import fast
from .._validation import as_vector, check_step_arguments, positive
from ..exceptions import InvalidParameterError, InvalidReferenceError
from ..references.sample import ReferenceSample
from ..robots.robot import Robot
from ..state import RobotState
from . import _kernels
from .joint_limits import joint_limit_weights
from .laws import null_space_term, orientation_error, orientation_law, position_error, position_law
from .pseudo_inverse import damped_weighted_pseudo_inverse
from .velocity_limits import limit_command

__all__ = ["ControlResult", "KinematicController"]


class ControlResult(NamedTuple):
    """Everything one controller step computed.

    Attributes:
        u: Joint velocity command, finite and within the limits, shape (n,) [rad/s].
        u_task: J_w^† v_c, the task part before limiting, shape (n,) [rad/s].
        u_null: α (I − J_w^† J) W⁻¹ σ, the null-space part before limiting, shape (n,) [rad/s].
        v_c: Cartesian command [v_p; v_o], shape (6,) [m/s, rad/s].
        e_p: Position error p_d − p, shape (3,) [m].
        e_q: Orientation error q ∗ q_d⁻¹, [e_qs, e_qv], shape (4,).
        weights: Diagonal of W (eq 8), shape (n,).
        scale: Uniform velocity-limit scaling factor applied (≤ 1).
        clipped: Joints whose outward motion was stopped at a position bound, shape (n,).
        damping: λ² of the damped pseudo-inverse (0 away from singularities).
        sigma_min: Smallest singular value of J W^{-1/2}.
    """

    u: NDArray[np.float64]
    u_task: NDArray[np.float64]
    u_null: NDArray[np.float64]
    v_c: NDArray[np.float64]
    e_p: NDArray[np.float64]
    e_q: NDArray[np.float64]
    weights: NDArray[np.float64]
    scale: float
    clipped: NDArray[np.bool_]
    damping: float
    sigma_min: float

    @property
    def position_error_norm(self) -> float:
        """‖e_p‖ [m]."""
        return float(np.linalg.norm(self.e_p))

    @property
    def orientation_error_norm(self) -> float:
        """‖e_qv‖ = sin(θ/2) for an orientation error θ."""
        return float(np.linalg.norm(self.e_q[1:]))


class KinematicController:
    r"""u = J_w^† v_c + α (I − J_w^† J) W⁻¹ σ (eqs 7, 14) with v_c = [v_p; v_o] (eqs 11/22, 13).

    Defaults are the paper's (§VI): K_p = 70 I s⁻¹, K_o = 70 I rad s⁻¹, α = −10⁻².

    Near a singularity (σ_min(J W^{-1/2}) < ``epsilon``) the pseudo-inverse is damped
    (:func:`~hrica.control.damped_weighted_pseudo_inverse`). The output then goes through
    :func:`~hrica.control.limit_command`: scaled into the velocity limits with its direction
    kept, and never pushing a joint beyond ``limit_margin`` [rad] of its position limits.

    :meth:`step_reference` is the definition: the composition of the public functions of
    eqs 7–15. :meth:`step` is the control loop's call: with the compiled path on
    (:mod:`hrica.fast`) and numpy float64 inputs of the right shapes it runs one compiled
    kernel that evaluates the same formulas (equal to rounding, tested); any other input, a
    joint at or beyond a limit, or the switch off, goes through :meth:`step_reference`.

    Args:
        robot: The robot to control.
        kp: K_p [1/s] (> 0).
        ko: K_o [1/s] (> 0).
        alpha: α of eq 14 (the paper's −10⁻² makes α σ descend the link potential).
        dt: Control period [s] (500 Hz), used by the position-bound guard.
        limit_margin: Distance kept from every joint position limit [rad].
        epsilon: Singular-region size for the damped pseudo-inverse.
        lambda_max: Maximum damping for the damped pseudo-inverse.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        kp: float = 70.0,
        ko: float = 70.0,
        alpha: float = -1e-2,
        dt: float = 1.0 / 500.0,
        limit_margin: float = np.deg2rad(1.0),
        epsilon: float = 0.04,
        lambda_max: float = 0.05,
    ) -> None:
        self.robot = robot
        self.kp = positive(kp, "kp")
        self.ko = positive(ko, "ko")
        try:
            self.alpha = float(alpha)
        except (TypeError, ValueError) as exc:
            raise InvalidParameterError(f"alpha must be a number, got {alpha!r}") from exc
        if not np.isfinite(self.alpha):
            raise InvalidParameterError(f"alpha must be finite, got {alpha!r}")
        self.dt = positive(dt, "dt")
        self.limit_margin = positive(limit_margin, "limit_margin", allow_zero=True)
        self.epsilon = positive(epsilon, "epsilon")
        self.lambda_max = positive(lambda_max, "lambda_max", allow_zero=True)
        self._lower = robot.lower
        self._upper = robot.upper
        if np.any(self._upper - self._lower <= 2 * self.limit_margin):
            raise InvalidParameterError(
                f"limit_margin {self.limit_margin} rad leaves no range for some joint"
            )
        self._vmax = robot.velocity_limit
        lo, hi, vmax = self._lower, self._upper, self._vmax
        # the compiled path needs finite limits (the general path handles any)
        self._compilable = bool(
            np.isfinite(lo).all() and np.isfinite(hi).all() and np.isfinite(vmax).all()
        ) and bool((vmax > 0).all())
        self._limits = _kernels.kernel_limits(lo, hi, vmax, self.limit_margin)
        self._none = np.zeros(0)  # "no σ", "no f_r" for the kernel
        if fast.enabled() and self._compilable:
            self._compile_kernel()

    def _compile_kernel(self) -> None:
        """Run the compiled kernel once (compiles it, or loads it from the disk cache)."""
        n = self.robot.nq
        q = 0.5 * (self._lower + self._upper)
        q.setflags(write=False)  # the types RobotState gives: read-only θ, J from Pinocchio
        z3 = np.zeros(3)
        ref = (z3, z3, np.array([1.0, 0.0, 0.0, 0.0]), z3)
        _kernels.step_kernel(
            np.zeros((6, n)), q, np.eye(4), ref, self._none, self._none, self._limits,
            self._gains(), np.empty(4 * n + 16), np.zeros(n, np.bool_),
        )  # fmt: skip

    def _gains(self) -> np.ndarray:
        """The gains of the compiled kernel (:data:`~hrica.control._kernels.GAINS`)."""
        return np.array((self.kp, self.ko, self.dt, self.alpha, self.epsilon, self.lambda_max))

    def step(
        self,
        state: RobotState,
        reference: ReferenceSample,
        sigma: ArrayLike | None = None,
        f_r: ArrayLike | None = None,
    ) -> ControlResult:
        """One control step at the state's current configuration (call ``state.update`` first).

        Args:
            state: Robot state, already updated at the measured θ.
            reference: Desired pose and velocities at this instant.
            sigma: σ of eq 14–16, shape (n,) (None: no secondary task).
            f_r: End-effector repulsive velocity of eq 22, shape (3,) [m/s] (None: none).

        Raises:
            InvalidReferenceError: a non-finite reference, or ‖q_d‖ ≠ 1 (beyond 10⁻⁶).
        """
        check_step_arguments(self.robot, state, reference)
        q = state.q
        n = q.shape[0]
        if not (
            fast.enabled() and self._compilable and n == self.robot.nq and _plain(reference, f_r)
        ):
            return self.step_reference(state, reference, sigma, f_r)
        s = self._none
        if sigma is not None:
            s = sigma
            if not (
                type(s) is np.ndarray
                and s.shape == q.shape
                and s.dtype == np.float64
                and math.isfinite(s @ s)  # one BLAS call; inf/NaN (or |σ| > 1e154) fail it
            ):
                return self.step_reference(state, reference, sigma, f_r)  # validates σ
            if not (s.flags.writeable and s.flags.c_contiguous):
                s = s.copy()  # the array type the kernel is compiled for
        buf = np.empty(4 * n + 16)
        clipped = np.empty(n, dtype=np.bool_)
        status = _kernels.step_kernel(
            state.jacobian(), q, state.data.oMf[state.ee_frame_id].homogeneous, tuple(reference),
            self._none if f_r is None else f_r, s, self._limits, self._gains(), buf, clipped,
        )  # fmt: skip
        if status != 0:  # a joint at a limit, a singular J W⁻¹ Jᵀ, a bad reference
            return self.step_reference(state, reference, sigma, f_r)
        w, u_task, u_null, u, v_c, e_p, e_q, out = _kernels.buffer_views(buf, n)
        scale, damping, sigma_min = out.tolist()
        return ControlResult(
            u, u_task, u_null, v_c, e_p, e_q, w, scale, clipped, damping, sigma_min
        )

    def step_reference(
        self,
        state: RobotState,
        reference: ReferenceSample,
        sigma: ArrayLike | None = None,
        f_r: ArrayLike | None = None,
    ) -> ControlResult:
        """The definition of :meth:`step`: the composition of the public functions of eqs 7–15.

        Takes any array-like input and joints at a limit; the compiled path of :meth:`step`
        is tested equal to it.
        """
        _check_reference(reference)
        q = state.q
        J = state.jacobian()
        e_p = position_error(reference.p_d, state.ee_position)
        e_q = orientation_error(state.ee_quaternion, reference.q_d)
        v_p = position_law(e_p, self.kp, reference.pdot_d, f_r)
        v_o = orientation_law(e_q, self.ko, reference.omega_d)
        v_c = np.concatenate((v_p, v_o))
        w = joint_limit_weights(q, self._lower, self._upper)
        pinv = damped_weighted_pseudo_inverse(J, w, self.epsilon, self.lambda_max)
        u_task = pinv.matrix @ v_c
        if sigma is None:
            u_null = np.zeros_like(u_task)
        else:
            s = as_vector(sigma, state.n, "sigma", InvalidParameterError)
            u_null = null_space_term(J, pinv.matrix, w, s, self.alpha)
        limited = limit_command(
            u_task + u_null, q, self._lower, self._upper, self._vmax, self.dt, self.limit_margin
        )
        return ControlResult(
            limited.u, u_task, u_null, v_c, e_p, e_q, w, limited.scale, limited.clipped,
            pinv.damping, pinv.sigma_min,
        )  # fmt: skip


_F8 = np.dtype(np.float64)


def _plain(reference: ReferenceSample, f_r: object) -> bool:
    """True if the reference (and f_r) are float64 vectors of the expected shapes (the
    native float64 dtype object: anything else takes the general path)."""
    nd, f8 = np.ndarray, _F8
    p, v, qd, w = reference  # unrolled: this runs at 500 Hz
    return (
        type(p) is nd and type(v) is nd and type(qd) is nd and type(w) is nd
        and p.dtype is f8 and v.dtype is f8 and qd.dtype is f8 and w.dtype is f8
        and p.shape == (3,) and v.shape == (3,) and qd.shape == (4,) and w.shape == (3,)
        and (f_r is None or (type(f_r) is nd and f_r.dtype is f8 and f_r.shape == (3,)))
    )  # fmt: skip


def _check_reference(ref: ReferenceSample) -> None:
    """Reject a non-finite reference or a non-unit q_d (references normalise at construction)."""
    flat = np.concatenate((ref.p_d, ref.pdot_d, ref.q_d, ref.omega_d))
    if flat.shape != (13,) or not np.isfinite(flat).all():
        raise InvalidReferenceError(
            "reference sample needs finite p_d (3,), pdot_d (3,), q_d (4,), omega_d (3,); got "
            f"p_d={np.asarray(ref.p_d).tolist()}, pdot_d={np.asarray(ref.pdot_d).tolist()}, "
            f"q_d={np.asarray(ref.q_d).tolist()}, omega_d={np.asarray(ref.omega_d).tolist()}"
        )
    norm = float(np.sqrt(flat[6:10] @ flat[6:10]))
    if abs(norm - 1.0) > 1e-6:
        raise InvalidReferenceError(
            f"reference q_d must be a unit quaternion [q_s, q_v], got norm {norm:.9g}; "
            "normalise it (hrica.references.unit_quaternion does, with a warning)"
        )
