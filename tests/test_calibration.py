"""Camera pose from one depth frame of the robot (point-to-capsule ICP)."""

from __future__ import annotations

import json

import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica.calibration import CalibrationError, calibrate_camera, capsule_residuals
from hrica.scenarios.paper import experiment_camera
from hrica.scene import KinectNoise, Scene, SyntheticKinect
from hrica.scene.scene import paper_environment


@pytest.fixture(scope="module")
def robot():
    return hrica.load_robot("dia10_left")


@pytest.fixture(scope="module")
def frame(robot):
    """A noisy Kinect frame of the robot at a non-home configuration, in the paper's room."""
    q = robot.q_home + np.linspace(-0.2, 0.2, robot.nq)
    camera = experiment_camera()
    scene = Scene(robot, paper_environment(), [])
    depth = SyntheticKinect(camera, KinectNoise(), seed=7).render(scene, 0.0, q).depth
    return q, depth, camera


def _error(a: pin.SE3, b: pin.SE3) -> tuple[float, float]:
    d = a.actInv(b)
    return float(np.linalg.norm(d.translation)), float(
        np.rad2deg(np.linalg.norm(pin.log3(d.rotation)))
    )


@pytest.mark.parametrize("seed", [21, 22, 23, 24])
def test_recovers_a_pose_perturbed_by_5_cm_and_5_degrees_to_5_mm_and_half_a_degree(
    robot, frame, seed
):
    q, depth, camera = frame
    rng = np.random.default_rng(seed)
    u, w = rng.normal(size=3), rng.normal(size=3)
    start = camera.pose * pin.SE3(pin.exp3(np.deg2rad(5.0) * w / np.linalg.norm(w)),
                                  0.05 * u / np.linalg.norm(u))  # fmt: skip
    assert _error(camera.pose, start)[0] == pytest.approx(0.05)
    res = calibrate_camera(robot, q, depth, camera.with_pose(start))
    dt, dr = _error(camera.pose, res.pose)
    assert dt <= 0.005 and dr <= 0.5
    assert res.converged and res.inliers > 1000
    assert res.residual_rms < 0.01  # the Kinect noise at 2.3 m, not a misfit
    assert res.correction_m == pytest.approx(0.05, abs=0.006)


def test_residual_gradient_is_the_normal_by_finite_differences():
    rng = np.random.default_rng(0)
    a, b, r = rng.normal(size=(3, 3)), rng.normal(size=(3, 3)), np.array([0.1, 0.2, 0.05])
    p = rng.normal(size=(50, 3)) * 2
    e, n = capsule_residuals(p, a, b, r)
    h = 1e-6
    for k in range(3):
        dp = np.zeros(3)
        dp[k] = h
        fd = (capsule_residuals(p + dp, a, b, r)[0] - capsule_residuals(p - dp, a, b, r)[0]) / (
            2 * h
        )
        np.testing.assert_allclose(fd, n[:, k], atol=1e-6)
    # brute force: the distance to densely sampled capsule axes
    s = np.linspace(0, 1, 20001)
    dense = np.stack([np.linalg.norm(p[:, None] - (a[i] + s[:, None] * (b[i] - a[i]))[None], axis=2)
                      .min(axis=1) - r[i] for i in range(3)])  # fmt: skip
    np.testing.assert_allclose(e, dense.min(axis=0), atol=1e-6)


def test_a_frame_without_the_robot_is_a_calibration_error(robot, frame):
    _, depth, camera = frame
    away = camera.with_pose(pin.SE3(np.eye(3), np.array([0.0, 0.0, 50.0])) * camera.pose)
    with pytest.raises(CalibrationError, match="points lie within"):
        calibrate_camera(robot, robot.q_home, depth, away)


def test_calibrate_camera_command_on_a_recorded_bag(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from hrica.cli import main

    bag = tmp_path / "run.bag"
    assert main(["record-sim", str(bag), "--duration", "0.1", "--no-human"]) == 0
    truth = json.loads(capsys.readouterr().out)["camera_pose_xyz_qwxyz"]
    start = np.array(truth)
    start[:3] += [0.03, -0.02, 0.02]
    assert main(["calibrate-camera", str(bag), "--initial-pose", *map(str, start)]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert np.linalg.norm(np.subtract(doc["pose_xyz_qwxyz"][:3], truth[:3])) < 0.005
    assert doc["replay_argument"].startswith("--camera-pose ")
