"""RobotState: Jacobians against finite differences on the manifold, quaternion order."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import hrica
from tests.jacobian_check import finite_difference_jacobian


@pytest.mark.parametrize("name", ["dia10_left", "dia10", "panda"])
def test_ee_jacobian_matches_finite_differences_on_the_manifold(name, rng):
    robot = hrica.load_robot(name)
    state = hrica.RobotState(robot)
    for _ in range(3):
        q = robot.random_configuration(rng, margin=0.1)
        state.update(q)
        J = state.jacobian()
        R0 = state.ee_rotation

        def pos(qq):
            state.update(qq)
            return state.ee_position

        def rot(qq, R0=R0):  # rotation vector of R(qq) R0ᵀ: its derivative is ω (base frame)
            state.update(qq)
            return pin.log3(state.ee_rotation @ R0.T)

        Jp = finite_difference_jacobian(robot.model, q, pos)
        Jo = finite_difference_jacobian(robot.model, q, rot)
        np.testing.assert_allclose(J[:3], Jp, atol=1e-6)
        np.testing.assert_allclose(J[3:], Jo, atol=1e-6)


@pytest.mark.parametrize("name", ["dia10_left", "dia10", "panda"])
def test_point_jacobian_of_points_on_links_matches_finite_differences(name, rng):
    robot = hrica.load_robot(name)
    state = hrica.RobotState(robot)
    q = robot.random_configuration(rng, margin=0.1)
    state.update(q)
    for cap in state.capsules():
        if cap.joint == 0:
            continue
        # a point on the capsule surface, fixed to its body
        offset_world = cap.a + 0.3 * (cap.b - cap.a) + np.array([0.0, 0.0, cap.radius])
        M = state.data.oMi[cap.joint]
        local = M.actInv(offset_world)
        Jp = state.point_jacobian(cap.joint, offset_world)

        def point(qq, j=cap.joint, local=local):
            state.update(qq)
            return state.data.oMi[j].act(local)

        fd = finite_difference_jacobian(robot.model, q, point)
        np.testing.assert_allclose(Jp, fd, atol=1e-6)
        state.update(q)


def test_quaternion_is_scalar_first_and_matches_the_rotation(dia10_left):
    state = hrica.RobotState(dia10_left)
    R = pin.rpy.rpyToMatrix(0.3, -0.2, 0.9)
    state.update(dia10_left.q_home)
    qs, qx, qy, qz = state.ee_quaternion
    assert qs == pytest.approx(1.0, abs=1e-6)  # R0 = I at home
    from hrica.control import quaternion_from_rotation, rotation_from_quaternion

    q = quaternion_from_rotation(R)
    np.testing.assert_allclose(rotation_from_quaternion(q), R, atol=1e-12)
    # scalar part is cos(θ/2)
    theta = np.linalg.norm(pin.log3(R))
    assert q[0] == pytest.approx(np.cos(theta / 2))
    del qx, qy, qz


def test_update_rejects_wrong_size_and_non_finite_configurations(dia10_left):
    state = hrica.RobotState(dia10_left)
    with pytest.raises(hrica.ConfigurationError, match="8 entries"):
        state.update(np.zeros(7))
    bad = dia10_left.q_home.copy()
    bad[3] = np.nan
    with pytest.raises(hrica.ConfigurationError, match="non-finite"):
        state.update(bad)


def test_state_q_is_read_only(dia10_left):
    state = hrica.RobotState(dia10_left)
    with pytest.raises(ValueError):
        state.q[0] = 1.0
