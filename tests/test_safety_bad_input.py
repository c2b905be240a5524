"""Bad input gets a clear hrica error (what was wrong, what is valid), never a NaN."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import hrica
from hrica import AvoidanceController
from hrica.avoidance import EndEffectorRepulsion, LinkPotentialField
from hrica.control import KinematicController, joint_limit_weights, limit_command
from hrica.exceptions import (
    ConfigurationError,
    DepthFrameError,
    HricaError,
    InvalidFrameError,
    InvalidParameterError,
    InvalidReferenceError,
    UnknownRobotError,
)
from hrica.obstacles import Obstacle
from hrica.perception import DepthCamera
from hrica.references import ConstantPose, ReferenceSample
from hrica.safety import PerceptionWatchdog, SafetyLayer, SpeedSeparationMonitor, SSMParameters


def _sample(p=(0.8, 0.6, 1.3), q=(1.0, 0.0, 0.0, 0.0)) -> ReferenceSample:
    z = np.zeros(3)
    return ReferenceSample(np.array(p, float), z, np.array(q, float), z)


def test_unknown_robot_name_lists_the_valid_names():
    with pytest.raises(UnknownRobotError) as info:
        hrica.load_robot("dia11")
    assert isinstance(info.value, HricaError)
    for name in hrica.available_robots():
        assert name in str(info.value)


def test_unknown_frame_name_lists_the_valid_frames(dia10_left):
    state = hrica.RobotState(dia10_left)
    with pytest.raises(InvalidFrameError) as info:
        state.jacobian("no_such_frame")
    assert "left_ee" in str(info.value) and "no_such_frame" in str(info.value)


@pytest.mark.parametrize(
    "q, what",
    [(np.zeros(7), "8 entries"), (np.zeros(9), "8 entries"), (np.full(8, np.nan), "non-finite")],
)
def test_configuration_of_wrong_size_or_nonfinite_is_rejected(dia10_left, q, what):
    state = hrica.RobotState(dia10_left)
    with pytest.raises(ConfigurationError, match=what):
        state.update(q)


def test_reference_with_nonfinite_values_is_rejected_by_the_controller(dia10_left):
    ctrl = KinematicController(dia10_left)
    state = hrica.RobotState(dia10_left)
    with pytest.raises(InvalidReferenceError, match="finite"):
        ctrl.step(state, _sample(p=(np.nan, 0.6, 1.3)))


def test_reference_with_non_unit_quaternion_is_rejected_by_the_controller(dia10_left):
    ctrl = KinematicController(dia10_left)
    state = hrica.RobotState(dia10_left)
    with pytest.raises(InvalidReferenceError, match="unit quaternion"):
        ctrl.step(state, _sample(q=(2.0, 0.0, 0.0, 0.0)))


def test_constant_pose_normalises_a_non_unit_quaternion_with_a_warning():
    with pytest.warns(UserWarning, match="normalised"):
        ref = ConstantPose([0.8, 0.6, 1.3], quaternion=[2.0, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(ref.sample(0.0).q_d, [1.0, 0.0, 0.0, 0.0])
    with pytest.raises(InvalidReferenceError, match="zero norm"):
        ConstantPose([0.8, 0.6, 1.3], quaternion=[0.0, 0.0, 0.0, 0.0])


def test_depth_frame_of_wrong_shape_or_dtype_is_rejected():
    cam = DepthCamera.kinect_v1("320x240")
    with pytest.raises(DepthFrameError, match=r"\(240, 320\)"):
        cam.back_project(np.zeros((480, 640)))
    with pytest.raises(DepthFrameError, match="dtype"):
        cam.back_project(np.zeros((240, 320), dtype=bool))


def test_all_zero_and_nan_depth_frames_give_an_empty_cloud_not_nan():
    cam = DepthCamera.kinect_v1("320x240")
    zero = cam.back_project(np.zeros((240, 320), dtype=np.uint16))
    assert zero.points.shape == (0, 3) and zero.n_no_measurement == 240 * 320
    bad = np.full((240, 320), np.nan)
    bad[0, 0] = np.inf
    nan = cam.back_project(bad)
    assert nan.points.shape == (0, 3) and nan.n_invalid == 240 * 320


def test_watchdog_rejects_an_all_zero_frame_and_a_burst_of_invalid_pixels():
    wd = PerceptionWatchdog()
    n = 240 * 320
    assert not wd.observe(0.0, n_pixels=n, n_blank=n).accepted
    assert not wd.observe(0.01, n_pixels=n, n_invalid=n // 4).accepted
    assert wd.observe(0.02, n_pixels=n, n_invalid=10, n_blank=100).accepted


def test_empty_obstacle_list_is_fine_and_empty_points_are_rejected(dia10_left):
    state = hrica.RobotState(dia10_left)
    step = AvoidanceController(dia10_left).step(state, _sample(p=state.ee_position), [])
    assert np.isfinite(step.u).all()
    with pytest.raises(InvalidParameterError, match="non-empty"):
        Obstacle.from_points(np.zeros((0, 3)))


@pytest.mark.parametrize("name", ["kp", "ko", "k", "eta_lim", "v_max", "rho", "b", "dt"])
@pytest.mark.parametrize("value", [0.0, -1.0, np.nan])
def test_nonpositive_or_nan_gains_are_rejected_naming_the_gain(dia10_left, name, value):
    with pytest.raises(InvalidParameterError, match=name):
        AvoidanceController(dia10_left, **{name: value})


def test_field_and_repulsion_reject_nonpositive_ranges():
    with pytest.raises(InvalidParameterError, match="eta_lim"):
        LinkPotentialField(eta_lim=0.0)
    with pytest.raises(InvalidParameterError, match="rho"):
        EndEffectorRepulsion(rho=-0.1)


def test_joint_limits_with_lower_not_below_upper_are_rejected():
    with pytest.raises(InvalidParameterError, match="lower < upper"):
        joint_limit_weights(np.zeros(2), np.array([0.0, 1.0]), np.array([1.0, 1.0]))


@pytest.mark.parametrize(
    "kwargs",
    [{"human_speed": 0.0}, {"reaction_time": -0.1}, {"intrusion": np.nan}, {"stop_time": 0.0}],
)
def test_ssm_parameters_outside_their_domain_are_rejected(kwargs):
    with pytest.raises(InvalidParameterError, match=next(iter(kwargs))):
        SSMParameters(**kwargs)


def test_ssm_rejects_a_command_of_the_wrong_size(dia10_left):
    state = hrica.RobotState(dia10_left)
    ssm = SpeedSeparationMonitor(dia10_left)
    d = AvoidanceController(dia10_left).field.compute(state, []).distances
    with pytest.raises(ConfigurationError, match="8 entries"):
        ssm.compute(state, np.zeros(3), d)


def test_watchdog_rejects_a_nonpositive_age():
    with pytest.raises(InvalidParameterError, match="max_age"):
        PerceptionWatchdog(max_age=0.0)


def test_limit_command_never_pushes_a_joint_outside_its_limits_further_out(dia10_left):
    lo, hi, vmax = dia10_left.lower, dia10_left.upper, dia10_left.velocity_limit
    q = dia10_left.q_home.copy()
    q[2] = hi[2] + 0.05  # beyond the upper limit
    q[4] = lo[4] - 0.05  # beyond the lower limit
    u = np.ones(8)
    u[4] = -1.0
    out = limit_command(u, q, lo, hi, vmax, 1 / 500, np.deg2rad(1.0)).u
    assert out[2] <= 0.0 and out[4] >= 0.0


def test_configuration_outside_the_limits_recovers_inward_under_the_safety_layer(dia10_left):
    robot = dia10_left
    q = robot.q_home.copy()
    q[3] = robot.upper[3] + 0.03
    state = hrica.RobotState(robot, q)
    ref = _sample(p=state.ee_position, q=state.ee_quaternion)
    plain = KinematicController(robot).step(state, ref)
    assert plain.u[3] <= 0.0  # the controller never pushes it out
    layer = SafetyLayer(AvoidanceController(robot))
    dt = 1 / 500
    for k in range(400):
        safe = layer.step(state, ref, [], k * dt, q=q)
        assert safe.u[3] <= 1e-12
        q = q + safe.u * dt
    assert q[3] < robot.upper[3]


def test_nonfinite_configuration_inside_the_safety_layer_stops_and_is_logged(dia10_left):
    layer = SafetyLayer(AvoidanceController(dia10_left))
    state = hrica.RobotState(dia10_left)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        safe = layer.step(state, _sample(p=state.ee_position), [], 0.0, q=np.full(8, np.nan))
    assert np.all(safe.u == 0.0)
    assert layer.incidents and layer.incidents[0].kind == "state"


def test_an_obstacle_mutated_inside_the_safety_layer_is_counted_reported_and_stops(dia10_left):
    # the safe profile does not raise: the incident names the obstacle, the robot stops
    import coal
    import pinocchio as pin

    layer = SafetyLayer(AvoidanceController(dia10_left))
    state = hrica.RobotState(dia10_left)
    ref = _sample(p=state.ee_position)
    at = pin.SE3(np.eye(3), state.ee_position + np.array([0.3, 0.0, 0.0]))
    ball = Obstacle.from_shape(coal.Sphere(0.1), at, label="ball")
    assert layer.step(state, ref, [ball], 0.0).mode.name == "NOMINAL" and not layer.incidents
    ball.geometry.radius = float("nan")
    safe = layer.step(state, ref, [ball], 0.002)
    assert safe.mode.name == "STOP"
    kinds = [i.kind for i in layer.incidents]
    assert kinds == ["controller", "fallback"]
    assert "InvalidObstacleError" in layer.incidents[0].message
    assert "ball" in layer.incidents[0].message and "radius" in layer.incidents[0].message
