"""The static environment cast once: every frame bit for bit the one-pass image (issue #16)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from hrica.perception import DepthCamera, look_at
from hrica.robots.registry import load_robot
from hrica.scene import (
    ENVIRONMENT,
    HUMAN,
    ROBOT,
    Box,
    KinectNoise,
    Plane,
    Scene,
    SceneCapsule,
    SyntheticKinect,
    paper_environment,
    raycast,
)
from hrica.scene.motions import WalkToward


def _camera(w=64, h=48):
    return DepthCamera(w, h, 50.0, 50.0, w / 2 - 0.5, h / 2 - 0.5,
                       look_at([3.0, 0.2, 1.0], [0.0, 0.0, 1.0]), 0.1, 10.0)  # fmt: skip


def _assert_same(a, b):
    for name in a._fields:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)


@pytest.mark.parametrize("seed", range(6))
def test_casting_the_tail_of_the_list_behind_equals_one_pass_bit_for_bit(seed):
    """Random capsules, rotated boxes and planes, with exact depth ties between the parts
    (the same primitive in both: the earlier one must win, as in one pass)."""
    rng = np.random.default_rng(seed)
    prims = []
    for _ in range(8):
        a = rng.uniform(-0.6, 0.6, 3) + np.array([0.0, 0.0, 1.0])
        prims.append(SceneCapsule(a, a + rng.uniform(-0.4, 0.4, 3), rng.uniform(0.03, 0.2),
                                  label=[ROBOT, HUMAN][int(rng.integers(2))]))  # fmt: skip
    for _ in range(3):
        R = pin.exp3(rng.normal(size=3))
        prims.append(Box(pin.SE3(R, rng.uniform(-0.5, 0.5, 3) + np.array([0.0, 0.0, 1.0])),
                         rng.uniform(0.05, 0.3, 3)))  # fmt: skip
    prims += [Plane([0.0, 0.0, 1.0], 0.0), Plane([1.0, 0.0, 0.0], -1.0)]
    prims.insert(int(rng.integers(3, 8)), prims[int(rng.integers(0, 3))])  # a tie
    cam = _camera()
    whole = raycast(cam, prims)
    for split in (0, 3, 7, len(prims) - 2, len(prims)):
        _assert_same(raycast(cam, prims[:split], raycast(cam, prims[split:])), whole)
    assert np.isfinite(whole.depth).any() and (whole.labels == ENVIRONMENT).any()


@pytest.mark.parametrize("resolution", ["320x240", "640x480"])
def test_kinect_frames_with_the_cached_environment_equal_the_one_pass_render(resolution):
    """The paper's room, a walking person and the robot at random θ: depth, truth and labels
    of every frame equal the one-pass ray cast with the same noise stream."""
    robot = load_robot("dia10_left")
    scene = Scene(robot, paper_environment(), [WalkToward()])
    cam = DepthCamera.kinect_v1(resolution)
    kinect = SyntheticKinect(cam, KinectNoise(), seed=3)
    reference = np.random.default_rng(3)
    rng = np.random.default_rng(0)
    for t in np.linspace(0.0, 12.0, 7):
        q = rng.uniform(robot.lower, robot.upper)
        frame = kinect.render(scene, float(t), q)
        prims, _ = scene.primitives(float(t), q)
        rc = raycast(cam, prims)
        z = KinectNoise().apply(rc.depth, rc.cos_incidence, reference)
        z[(z < cam.near) | (z > cam.far)] = 0.0
        np.testing.assert_array_equal(frame.depth, z)
        np.testing.assert_array_equal(frame.depth_true, rc.depth)
        np.testing.assert_array_equal(frame.labels, rc.labels)
    assert kinect._static is not None and kinect._static[0] == tuple(scene.environment)


def test_a_changed_environment_is_cast_again():
    cam = _camera()
    scene = Scene(None, [Plane([0.0, 0.0, 1.0], 0.0)])
    kinect = SyntheticKinect(cam, KinectNoise.off())
    first = kinect.render(scene, 0.0).depth_true
    scene.environment.append(Box.from_bounds((0.0, -0.3, 0.0), (0.4, 0.3, 1.2), "crate"))
    second = kinect.render(scene, 0.0).depth_true
    np.testing.assert_array_equal(second, raycast(cam, scene.primitives(0.0)[0]).depth)
    assert (second < first).any()
