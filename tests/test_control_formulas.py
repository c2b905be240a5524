"""The paper's formulas (eqs 7–15) against independent derivations."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import hrica
from hrica.control import (
    damped_weighted_pseudo_inverse,
    joint_limit_gradient,
    joint_limit_weights,
    limit_command,
    null_space_term,
    orientation_error,
    quaternion_conjugate,
    quaternion_from_rotation,
    quaternion_product,
    weighted_pseudo_inverse,
)


def _H(q, lo, hi):
    """The joint-limit criterion whose gradient eq 9 is (Bjerkeng et al. 2011; Chan & Dubey)."""
    return np.sum((hi - lo) ** 2 / (4 * (hi - q) * (q - lo)))


def test_eq9_is_the_gradient_of_the_joint_limit_criterion(rng):
    lo = -rng.uniform(0.5, 3, 8)
    hi = rng.uniform(0.5, 3, 8)
    for _ in range(20):
        q = rng.uniform(lo * 0.99, hi * 0.99)
        h = 1e-7
        fd = np.array(
            [(_H(q + h * e, lo, hi) - _H(q - h * e, lo, hi)) / (2 * h) for e in np.eye(8)]
        )
        np.testing.assert_allclose(joint_limit_gradient(q, lo, hi), fd, rtol=1e-5, atol=1e-6)


def test_eq9_written_out_in_numpy_matches():
    lo, hi = np.array([-1.0, -2.0]), np.array([2.0, 0.5])
    q = np.array([0.3, -1.9])
    num = (hi - lo) ** 2 * (2 * q - hi - lo)
    den = 4 * (q - hi) ** 2 * (q - lo) ** 2
    np.testing.assert_allclose(joint_limit_gradient(q, lo, hi), num / den)
    np.testing.assert_allclose(joint_limit_weights(q, lo, hi), 1 + np.abs(num / den))


def test_weights_are_one_at_mid_range_and_grow_without_bound_at_limits():
    lo, hi = np.array([-1.0]), np.array([3.0])
    assert joint_limit_weights(np.array([1.0]), lo, hi)[0] == pytest.approx(1.0)
    w = [joint_limit_weights(np.array([3.0 - eps]), lo, hi)[0] for eps in (1e-1, 1e-2, 1e-3)]
    assert w[0] < w[1] < w[2] and w[2] > 1e5
    assert np.isinf(joint_limit_weights(np.array([3.0]), lo, hi)[0])
    assert np.isinf(joint_limit_weights(np.array([3.5]), lo, hi)[0])  # beyond: frozen


def test_limits_with_lower_not_below_upper_are_rejected():
    with pytest.raises(hrica.InvalidParameterError, match="lower < upper"):
        joint_limit_weights(np.zeros(2), np.array([0.0, 1.0]), np.array([1.0, 1.0]))


def test_weighted_pseudo_inverse_is_a_right_inverse(rng):
    for _ in range(10):
        J = rng.normal(size=(6, 8))
        w = rng.uniform(1, 50, 8)
        P = weighted_pseudo_inverse(J, w)
        np.testing.assert_allclose(J @ P, np.eye(6), atol=1e-10)
        # and it is eq 7 written out
        Wi = np.diag(1 / w)
        np.testing.assert_allclose(P, Wi @ J.T @ np.linalg.inv(J @ Wi @ J.T), atol=1e-10)


def test_weighted_pseudo_inverse_minimises_the_weighted_norm(rng):
    J = rng.normal(size=(6, 8))
    w = rng.uniform(1, 10, 8)
    v = rng.normal(size=6)
    u = weighted_pseudo_inverse(J, w) @ v
    N = np.linalg.svd(J)[2][6:].T  # null-space basis
    for _ in range(20):
        other = u + N @ rng.normal(size=2) * 0.1
        assert u @ (w * u) <= other @ (w * other) + 1e-12


def test_joint_speed_goes_to_zero_as_the_joint_approaches_its_limit(dia10_left):
    state = hrica.RobotState(dia10_left)
    J = state.jacobian()
    v = np.array([0.1, 0.0, 0.05, 0.1, 0.0, 0.0])
    lo, hi = dia10_left.lower, dia10_left.upper
    speeds = []
    for eps in (0.3, 0.03, 0.003, 0.0003):
        q = state.q.copy()
        q[2] = hi[2] - eps
        w = joint_limit_weights(q, lo, hi)
        speeds.append(abs((weighted_pseudo_inverse(J, w) @ v)[2]))
    assert all(a > b for a, b in itertools.pairwise(speeds))
    assert speeds[-1] < 1e-6


def test_damped_inverse_equals_eq7_away_from_singularities_and_bounds_speed_at_one(dia10):
    rng = np.random.default_rng(1)
    J = rng.normal(size=(6, 8))
    w = np.ones(8)
    d = damped_weighted_pseudo_inverse(J, w)
    assert d.damping == 0.0
    np.testing.assert_allclose(d.matrix, weighted_pseudo_inverse(J, w), atol=1e-12)
    # the DIA10 at zero: arm stretched straight, a singular configuration
    state = hrica.RobotState(dia10, np.zeros(15))
    J = state.jacobian()
    d = damped_weighted_pseudo_inverse(J, np.ones(15))
    assert d.sigma_min < 1e-8 and d.damping > 0
    assert np.all(np.isfinite(d.matrix)) and np.abs(d.matrix).max() < 1e3


def test_null_space_term_leaves_the_end_effector_velocity_unchanged(rng):
    J = rng.normal(size=(6, 8))
    w = rng.uniform(1, 5, 8)
    P = weighted_pseudo_inverse(J, w)
    sigma = rng.normal(size=8)
    u_null = null_space_term(J, P, w, sigma, alpha=-0.01)
    np.testing.assert_allclose(J @ u_null, np.zeros(6), atol=1e-12)
    # eq 14 written out: α (I − J_w^† J) W⁻¹ σ
    np.testing.assert_allclose(u_null, -0.01 * (np.eye(8) - P @ J) @ (sigma / w), atol=1e-12)


def test_quaternion_error_is_identity_iff_aligned_and_equals_R_Rd_T(rng):
    import pinocchio as pin

    for _ in range(10):
        R = pin.exp3(rng.normal(size=3))
        Rd = pin.exp3(rng.normal(size=3))
        e = orientation_error(quaternion_from_rotation(R), quaternion_from_rotation(Rd))
        e_ref = quaternion_from_rotation(R @ Rd.T)
        np.testing.assert_allclose(e, e_ref, atol=1e-12)
        same = orientation_error(quaternion_from_rotation(R), quaternion_from_rotation(R))
        np.testing.assert_allclose(same, [1, 0, 0, 0], atol=1e-12)


def test_quaternion_product_composes_rotations(rng):
    import pinocchio as pin

    from hrica.control import rotation_from_quaternion

    A, B = pin.exp3(rng.normal(size=3)), pin.exp3(rng.normal(size=3))
    qa, qb = quaternion_from_rotation(A), quaternion_from_rotation(B)
    np.testing.assert_allclose(
        rotation_from_quaternion(quaternion_product(qa, qb)), A @ B, atol=1e-12
    )
    np.testing.assert_allclose(
        quaternion_product(qa, quaternion_conjugate(qa)), [1, 0, 0, 0], atol=1e-12
    )


def test_limit_command_keeps_direction_and_never_pushes_past_a_bound():
    lo, hi = -np.ones(3), np.ones(3)
    vmax = np.array([1.0, 2.0, 1.0])
    u = np.array([4.0, 2.0, -1.0])
    out = limit_command(u, np.zeros(3), lo, hi, vmax, 0.002, 0.01)
    np.testing.assert_allclose(out.u, u / 4.0)
    assert out.scale == pytest.approx(0.25)
    # at the bound (and beyond it) outward motion is cut, inward motion is kept
    q = np.array([0.99, 1.2, -0.995])
    out = limit_command(np.array([0.5, 0.5, 0.5]), q, lo, hi, vmax, 0.002, 0.01)
    assert out.u[0] == 0.0 and out.u[1] == 0.0 and out.u[2] == 0.5
    out = limit_command(np.array([-0.5, -0.5, -0.5]), q, lo, hi, vmax, 0.002, 0.01)
    assert out.u[2] == pytest.approx(
        (-0.99 + 0.995) / 0.002 * 0 + min(0.0, (-0.99 + 0.995) / 0.002)
    )
    assert out.u[0] == -0.5 and out.u[1] == -0.5
    # a non-finite command never leaves: it becomes a stop
    out = limit_command(np.array([np.nan, 0.0, 0.0]), np.zeros(3), lo, hi, vmax, 0.002, 0.01)
    np.testing.assert_array_equal(out.u, np.zeros(3))


def _assert_same_result(a, b):
    for name, x, y in zip(a._fields, a, b, strict=True):
        # σ_min = √λ_min: a rounding-level change of λ_min ≈ 0 moves it by up to ~1e-8
        atol = 1e-7 if name == "sigma_min" else 1e-12
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=atol, err_msg=name)


@pytest.mark.parametrize("name", ["dia10_left", "dia10", "panda"])
def test_compiled_step_equals_the_composition_of_the_public_formulas(
    name, rng, request, monkeypatch
):
    from hrica import fast
    from hrica.control import KinematicController
    from hrica.references.sample import ReferenceSample

    if not fast.available():
        pytest.skip("numba not installed: no compiled kernel")
    monkeypatch.setattr(fast, "_enabled", True)
    robot = request.getfixturevalue(name)
    ctrl = KinematicController(robot)
    state = hrica.RobotState(robot)
    lo, hi = robot.lower, robot.upper
    for trial in range(40):
        q = rng.uniform(lo + 1e-3, hi - 1e-3)
        if trial % 4 == 1:  # one joint a hair inside a limit, one outside the margin
            q[trial % robot.nq] = hi[trial % robot.nq] - 1e-9
            q[(trial + 1) % robot.nq] = lo[(trial + 1) % robot.nq] + 1e-4
        if trial % 4 == 2:  # at (and beyond) a limit: the general path
            q[trial % robot.nq] = hi[trial % robot.nq]
        if trial == 3 and name == "dia10":
            q = np.zeros(robot.nq)  # stretched arm: singular, damped
        state.update(q)
        qd = rng.normal(size=4)
        ref = ReferenceSample(
            state.ee_position + rng.normal(0, 0.2, 3),
            rng.normal(0, 0.5, 3),
            qd / np.linalg.norm(qd),
            rng.normal(0, 0.5, 3),
        )
        sigma = rng.normal(0, 10, robot.nq) if trial % 2 else None
        f_r = rng.normal(0, 0.3, 3) if trial % 3 else None
        fast = ctrl.step(state, ref, sigma, f_r)
        _assert_same_result(fast, ctrl.step_reference(state, ref, sigma, f_r))
        # and with list inputs (the general path) the same
        as_lists = ReferenceSample(*(list(x) for x in ref))
        _assert_same_result(fast, ctrl.step(state, as_lists, sigma, f_r))
    with pytest.raises(hrica.InvalidParameterError, match="sigma"):
        ctrl.step(state, ref, np.full(robot.nq, np.nan))


def test_with_the_switch_off_the_step_is_the_reference_and_never_calls_the_kernel(
    dia10_left, monkeypatch
):
    from hrica import fast
    from hrica.control import KinematicController, _kernels
    from hrica.references import ConstantPose

    def kernel(*args):
        raise AssertionError("the compiled kernel ran with hrica.fast off")

    state = hrica.RobotState(dia10_left)
    state.update(dia10_left.q_home + 0.05)
    ref = ConstantPose(state.ee_position + 0.01).sample(0.0)
    sigma = np.linspace(-1.0, 1.0, dia10_left.nq)
    with fast.disabled():
        monkeypatch.setattr(_kernels, "step_kernel", kernel)
        ctrl = KinematicController(dia10_left)
        step = ctrl.step(state, ref, sigma)
        _assert_same_result(step, ctrl.step_reference(state, ref, sigma))
