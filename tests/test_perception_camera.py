"""DepthCamera: eqs 23–24 by hand, projection round trips, range gating, bad frames."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from hrica.exceptions import DepthFrameError, InvalidParameterError
from hrica.perception import DepthCamera, look_at


def _camera(pose: pin.SE3 | None = None) -> DepthCamera:
    return DepthCamera(8, 6, 100.0, 120.0, 3.5, 2.5, pose or pin.SE3.Identity(), 0.5, 5.0)


def test_back_projection_matches_hand_computed_pixels_eq23():
    cam = _camera()
    depth = np.zeros((6, 8))
    depth[0, 0] = 2.0  # x_p = 0, y_p = 0
    depth[4, 7] = 1.0  # x_p = 7, y_p = 4
    bp = cam.back_project(depth)
    assert bp.pixels.tolist() == [0, 4 * 8 + 7]
    # eq 23 by hand: x_d = (x_p − x_d0) z_p / (f α_x), y_d = (y_p − y_d0) z_p / (f α_y)
    np.testing.assert_allclose(bp.points[0], [(0 - 3.5) * 2 / 100, (0 - 2.5) * 2 / 120, 2.0])
    np.testing.assert_allclose(bp.points[1], [(7 - 3.5) / 100, (4 - 2.5) / 120, 1.0])


def test_back_projection_applies_extrinsics_eq24():
    R = pin.rpy.rpyToMatrix(0.3, -0.2, 1.1)
    p = np.array([0.4, -1.0, 2.0])
    cam_id, cam = _camera(), _camera(pin.SE3(R, p))
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.6, 4.0, (6, 8))
    np.testing.assert_allclose(
        cam.back_project(depth).points, cam_id.back_project(depth).points @ R.T + p
    )


def test_project_inverts_back_project_for_every_pixel():
    cam = DepthCamera.kinect_v1("320x240")
    rng = np.random.default_rng(1)
    depth = rng.uniform(cam.near, cam.far, cam.shape)
    bp = cam.back_project(depth)
    proj = cam.project(bp.points)
    v, u = np.divmod(bp.pixels, cam.width)
    np.testing.assert_allclose(proj.pixels[:, 0], u, atol=1e-9)
    np.testing.assert_allclose(proj.pixels[:, 1], v, atol=1e-9)
    np.testing.assert_allclose(proj.depth, depth.reshape(-1), atol=1e-12)


def test_range_gating_zero_and_nonfinite_pixels_are_dropped_and_counted():
    cam = _camera()
    depth = np.full((6, 8), 1.0)
    depth[0, :3] = 0.0  # no measurement
    depth[1, 0], depth[1, 1] = 0.49, 5.01  # out of [0.5, 5]
    depth[2, 0], depth[2, 1], depth[2, 2] = np.nan, np.inf, -1.0  # invalid
    bp = cam.back_project(depth)
    assert (bp.n_no_measurement, bp.n_out_of_range, bp.n_invalid) == (3, 2, 3)
    assert len(bp.points) == 48 - 8
    assert np.all(np.isfinite(bp.points))


def test_uint16_millimetres_equal_float_metres():
    cam = _camera()
    mm = np.arange(48, dtype=np.uint16).reshape(6, 8) * 50 + 600
    a = cam.back_project(mm)
    b = cam.back_project(mm.astype(float) / 1000.0)
    np.testing.assert_allclose(a.points, b.points)
    c = cam.back_project((mm * 5).astype(np.uint16), depth_scale=5000)
    np.testing.assert_allclose(c.points, b.points)


def test_all_zero_frame_gives_an_empty_cloud():
    bp = _camera().back_project(np.zeros((6, 8), np.uint16))
    assert bp.points.shape == (0, 3) and bp.n_no_measurement == 48


@pytest.mark.parametrize(
    "frame",
    [np.zeros((8, 6)), np.zeros((6, 8, 3)), np.zeros((6, 8), bool), np.full((6, 8), "a")],
)
def test_wrong_shape_or_dtype_raises_depth_frame_error(frame):
    with pytest.raises(DepthFrameError):
        _camera().back_project(frame)


def test_bad_depth_scale_raises():
    with pytest.raises(DepthFrameError, match="depth_scale"):
        _camera().back_project(np.ones((6, 8), np.uint16), depth_scale=0)


def test_kinect_presets_and_paper_pose():
    hi = DepthCamera.kinect_v1("640x480")
    lo = DepthCamera.kinect_v1("320x240")
    assert (lo.width, lo.height, hi.width, hi.height) == (320, 240, 640, 480)
    assert lo.fx == pytest.approx(hi.fx / 2) and lo.cy == pytest.approx(hi.cy / 2)
    assert (lo.near, lo.far) == (0.8, 4.0)
    near = DepthCamera.kinect_v1(near_mode=True)
    assert (near.near, near.far) == (0.4, 3.0)
    np.testing.assert_allclose(lo.pose.translation, [2.25, 0.0, 0.96])
    # optical axis toward the robot (−x), image x to the robot's left (+y), image y down
    np.testing.assert_allclose(lo.pose.rotation[:, 2], [-1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(lo.pose.rotation[:, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(lo.pose.rotation[:, 1], [0, 0, -1], atol=1e-12)
    with pytest.raises(InvalidParameterError, match="320x240"):
        DepthCamera.kinect_v1("1024x768")


def test_look_at_puts_the_target_on_the_optical_axis():
    eye, target = np.array([1.0, 2.0, 1.5]), np.array([-0.3, 0.1, 0.4])
    cam = DepthCamera.kinect_v1().with_pose(look_at(eye, target))
    proj = cam.project(target)
    np.testing.assert_allclose(proj.pixels[0], [cam.cx, cam.cy], atol=1e-9)
    assert proj.depth[0] == pytest.approx(np.linalg.norm(target - eye))
    with pytest.raises(InvalidParameterError):
        look_at(eye, eye)
    with pytest.raises(InvalidParameterError, match="parallel"):
        look_at([0, 0, 0], [0, 0, 1])


def test_points_behind_the_camera_project_to_nan():
    proj = _camera().project([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0]])
    assert np.all(np.isnan(proj.pixels[0])) and np.all(np.isfinite(proj.pixels[1]))


def test_invalid_camera_parameters_raise():
    with pytest.raises(InvalidParameterError):
        DepthCamera(0, 6, 100.0, 100.0, 3.0, 3.0, pin.SE3.Identity())
    with pytest.raises(InvalidParameterError, match="near < far"):
        DepthCamera(8, 6, 100.0, 100.0, 3.0, 3.0, pin.SE3.Identity(), 2.0, 1.0)
