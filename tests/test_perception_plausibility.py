"""Depth frames that cannot mean "no obstacle": implausible frames warn, impossible ones raise,
and the safe profile's watchdog rejects the implausible ones (issue 14, case 2)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from hrica.exceptions import DepthFrameError
from hrica.perception import DepthCamera, Perception
from hrica.perception.plausibility import (
    DepthPlausibilityWarning,
    assess_depth_frame,
    check_depth_input,
)
from hrica.robots.registry import load_robot
from hrica.safety import PerceptionWatchdog
from hrica.scene import KeyframedWalk, KinectNoise, Scene, SyntheticKinect, WalkToward

CAM = DepthCamera.kinect_v1("320x240")  # range [0.8, 4.0] m


@pytest.fixture(scope="module")
def frame(robot):
    w = WalkToward()
    return SyntheticKinect(CAM, KinectNoise(), seed=3).render(
        Scene.paper(robot, [w]), w.keyframes[1].t + 1.0
    )


@pytest.fixture(scope="module")
def per(robot):
    return Perception(robot, CAM)


def test_a_synthetic_kinect_frame_is_plausible_in_metres_and_in_millimetres(frame, per):
    v = assess_depth_frame(frame.depth, CAM.near, CAM.far)
    assert v.plausible and v.valid_fraction > 0.8 and CAM.near < v.median < CAM.far
    mm = np.rint(frame.depth * 1000).astype(np.uint16)
    assert assess_depth_frame(mm, CAM.near, CAM.far).plausible
    with warnings.catch_warnings():
        warnings.simplefilter("error", DepthPlausibilityWarning)
        out = per.process(frame.depth, frame.stamp, frame.q)
    assert out.obstacles and per.plausibility.plausible


@pytest.mark.parametrize(
    "depth, reason",
    [
        (np.full(CAM.shape, 2000.0), "looks like millimetres"),  # mm passed as float metres
        (np.full(CAM.shape, np.nan), "NaN"),
        (np.zeros(CAM.shape), "every pixel is 0"),
        (np.zeros(CAM.shape, np.uint16), "every pixel is 0"),
        (np.full(CAM.shape, 9.0), "outside the sensor range"),
        (np.full(CAM.shape, 0.002), "outside the sensor range"),  # metres given as km
    ],
)
def test_an_implausible_frame_warns_instead_of_reporting_no_obstacles(per, robot, depth, reason):
    with pytest.warns(DepthPlausibilityWarning, match=reason):
        out = per.process(depth, 0.0, robot.q_home)
    assert out.obstacles == []  # the pipeline still says no obstacle, but no longer silently
    assert not per.plausibility.plausible


def test_the_millimetre_frame_gives_the_same_obstacles_with_its_scale(frame, per):
    mm = frame.depth * 1000.0
    with pytest.warns(DepthPlausibilityWarning, match="depth_scale=1000"):
        assert per.process(mm, frame.stamp, frame.q).obstacles == []
    scaled = Perception(per.robot, CAM, depth_scale=1000.0).process(mm, frame.stamp, frame.q)
    ref = per.process(frame.depth, frame.stamp, frame.q)
    assert [len(o.points) for o in scaled.obstacles] == [len(o.points) for o in ref.obstacles]


@pytest.mark.parametrize(
    "depth, what",
    [
        (np.full(CAM.shape, 100, np.int8), "int8 holds at most 0.127 m"),
        (np.full(CAM.shape, 200, np.uint8), "uint8 holds at most 0.255 m"),
        (np.ones(CAM.shape, bool), "bool cannot be a depth image"),
        (np.ones(CAM.shape, complex), "complex128 cannot be a depth image"),
        (np.full(CAM.shape, -5, np.int32), "≥ 0"),
        (np.zeros((*CAM.shape, 3)), "2-D"),
    ],
)
def test_a_frame_that_cannot_be_a_depth_image_raises(per, robot, depth, what):
    with pytest.raises(DepthFrameError, match=what):
        per.process(depth, 0.0, robot.q_home)


@pytest.mark.parametrize("stamp", [np.nan, np.inf, "now", None])
def test_a_stamp_that_is_not_a_finite_time_is_refused(per, robot, stamp):
    with pytest.raises(DepthFrameError, match="stamp"):
        per.process(np.zeros(CAM.shape), stamp, robot.q_home)


def test_perception_says_how_to_load_a_robot_given_by_name():
    with pytest.raises(TypeError, match=r"hrica.load_robot\('dia10_left'\)"):
        Perception("dia10_left", CAM)  # type: ignore[arg-type]


def test_an_int8_frame_is_allowed_by_a_camera_scale_that_fits_it():
    # 1 unit per cm: int8 holds 1.27 m, above a near limit of 0.4 m
    near = DepthCamera.kinect_v1("320x240", near_mode=True).near
    assert check_depth_input(np.zeros((2, 2), np.int8), 0.0, near, 100.0).dtype == np.int8


def test_the_watchdog_rejects_a_frame_out_of_range_and_stops_the_robot(frame, per):
    wd = PerceptionWatchdog(0.1, detect_frozen=False)
    good = per.process(frame.depth, 0.0, frame.q)
    n = frame.depth.size
    counts = dict(n_pixels=n, n_invalid=good.n_invalid, n_blank=good.n_no_measurement)
    assert wd.observe(0.0, n_out_of_range=good.n_out_of_range, **counts).accepted
    assert not wd.status(0.05).stop
    with pytest.warns(DepthPlausibilityWarning):
        bad = per.process(frame.depth * 1000.0, 0.05, frame.q)
    assert bad.n_out_of_range > 0.5 * n
    verdict = wd.observe(
        0.05, n_pixels=n, n_invalid=bad.n_invalid, n_blank=bad.n_no_measurement,
        n_out_of_range=bad.n_out_of_range,
    )  # fmt: skip
    assert not verdict.accepted and wd.rejected["implausible"] == 1
    assert wd.status(0.2).stop  # no accepted frame since 0.0: stale after max_age


def test_perception_says_how_to_make_a_camera(robot):
    with pytest.raises(TypeError, match=r"DepthCamera.kinect_v1\('320x240'\)"):
        Perception(robot, "kinect")  # type: ignore[arg-type]


def test_a_scene_without_walls_is_plausible_but_measurements_out_of_range_still_warn():
    """An open scene (a Panda and a person, nothing behind them: 4 % of the pixels measure)
    leaves most pixels without a measurement: only the pixels that hit something are judged,
    and they are in range. The same few measurements in the wrong units, or out of range,
    still warn."""
    panda = load_robot("panda")
    person = KeyframedWalk([(0.0, 1.3, 0.9), (1.0, 1.3, 0.9)])
    scene = Scene(panda, humans=[person])
    frame = SyntheticKinect(CAM, KinectNoise(), seed=3).render(scene, 0.5, panda.q_home)
    v = assess_depth_frame(frame.depth, CAM.near, CAM.far)
    assert v.valid_fraction < 0.1  # the old rule (10 % of all pixels) warned here
    assert v.plausible and 0.0 < v.measured_fraction < 0.1
    with warnings.catch_warnings():
        warnings.simplefilter("error", DepthPlausibilityWarning)
        Perception(panda, CAM).process(frame.depth, frame.stamp, panda.q_home)
    sparse = np.zeros(CAM.shape)
    sparse[100:110, 150:160] = 2.0  # a hundred pixels in range: plausible
    assert assess_depth_frame(sparse, CAM.near, CAM.far).plausible
    sparse[100:110, 150:160] = 2000.0  # the same pixels in millimetres as metres
    assert "millimetres" in " ".join(assess_depth_frame(sparse, CAM.near, CAM.far).reasons)
    sparse[100:110, 150:160] = 9.0  # out of range
    assert "outside the sensor range" in " ".join(
        assess_depth_frame(sparse, CAM.near, CAM.far).reasons
    )
