"""The Perception pipeline end to end on synthetic frames."""

from __future__ import annotations

import numpy as np
import pytest

from hrica.exceptions import ConfigurationError, DepthFrameError, InvalidParameterError
from hrica.perception import (
    KEPT,
    STAGES,
    DepthCamera,
    JointHistory,
    Perception,
)
from hrica.scene import HUMAN, ROBOT, KinectNoise, Scene, SyntheticKinect, WalkToward


@pytest.fixture(scope="module")
def setup(robot):
    w = WalkToward()
    cam = DepthCamera.kinect_v1("320x240")
    f = SyntheticKinect(cam, KinectNoise(), seed=3).render(Scene.paper(robot, [w]),
                                                           w.keyframes[1].t + 1.0)  # fmt: skip
    return cam, f


def test_fates_partition_the_cloud_and_every_stage_is_timed(robot, setup):
    cam, f = setup
    per = Perception(robot, cam)
    out = per.process(f.depth, f.stamp, f.q)
    assert set(out.timings_ms) == {*STAGES, "total"}
    assert all(v >= 0 for v in out.timings_ms.values())
    assert out.timings_ms["total"] >= sum(out.timings_ms[s] for s in STAGES) - 1e-6
    masks = [out.kept, out.robot_removed, out.outside_workspace, out.outside_influence]
    assert np.all(np.sum(masks, axis=0) + (out.fate == 4) == 1)
    assert len(out.points) + out.n_invalid + out.n_no_measurement + out.n_out_of_range == 76800
    # obstacles are the kept points, cluster by cluster
    assert sum(len(o.points) for o in out.obstacles) == out.kept.sum()
    for k, o in enumerate(out.obstacles):
        np.testing.assert_array_equal(o.points, out.points[out.cluster == k])
        assert o.resolution == 0.02 and o.stamp == f.stamp
    lab = f.labels.reshape(-1)[out.pixels]
    assert (out.kept & (lab == ROBOT)).sum() <= 0.001 * (lab == ROBOT).sum()
    assert (out.kept & (lab == HUMAN)).sum() > 1000  # the person is an obstacle


def test_uint16_millimetres_give_the_same_result(robot, setup):
    cam, f = setup
    per = Perception(robot, cam)
    mm = np.rint(f.depth * 1000).astype(np.uint16)
    a = per.process(mm, f.stamp, f.q)
    b = per.process(mm / 1000.0, f.stamp, f.q)
    np.testing.assert_array_equal(a.fate, b.fate)


def test_all_zero_frame_gives_no_obstacles_and_nan_pixels_are_counted(robot):
    cam = DepthCamera.kinect_v1("320x240")
    per = Perception(robot, cam)
    out = per.process(np.zeros(cam.shape, np.uint16), 0.0, robot.q_home)
    assert out.obstacles == [] and out.points.shape == (0, 3) and out.n_no_measurement == 76800
    d = np.full(cam.shape, np.nan)
    d[100, 100] = 2.0
    out = per.process(d, 0.0, robot.q_home)
    assert out.n_invalid == 76799 and len(out.points) == 1


def test_bad_frames_and_histories_raise(robot):
    cam = DepthCamera.kinect_v1("320x240")
    per = Perception(robot, cam)
    with pytest.raises(DepthFrameError, match="shape"):
        per.process(np.zeros((480, 640)), 0.0, robot.q_home)
    with pytest.raises(ConfigurationError):
        per.process(np.zeros(cam.shape), 0.0, JointHistory(robot.nq))
    with pytest.raises(ConfigurationError):
        per.process(np.zeros(cam.shape), 0.0, np.zeros(3))
    with pytest.raises(InvalidParameterError):
        Perception(robot, cam, eta_lim=0.01, margin=0.05)
    with pytest.raises(InvalidParameterError):
        Perception(robot, cam, method="boxes")


def test_pipeline_uses_the_configuration_at_capture_time(robot):
    cam = DepthCamera.kinect_v1("320x240")
    kin = SyntheticKinect(cam, KinectNoise.off())
    scene = Scene.paper(robot, [])
    q0, qdot = robot.q_home.copy(), np.ones(robot.nq)
    hist = JointHistory(robot.nq)
    for t in np.arange(0.0, 1.1, 0.002):
        hist.append(t, q0 + qdot * t)
    f = kin.render(scene, 1.0, q0 + qdot * 1.0)
    hist_late = JointHistory(robot.nq)
    for t in np.arange(0.0, 1.1, 0.002):
        hist_late.append(t, q0 + qdot * t)
    aligned = Perception(robot, cam, method="capsules").process(f.depth, 1.0, hist)
    late = Perception(robot, cam, method="capsules", align_capture_time=False).process(
        f.depth, 1.0, hist_late
    )
    np.testing.assert_allclose(aligned.q, q0 + qdot)
    lab = f.labels.reshape(-1)[aligned.pixels]
    assert (aligned.fate[lab == ROBOT] != KEPT).all()
    assert (late.fate[lab == ROBOT] == KEPT).sum() > 100
