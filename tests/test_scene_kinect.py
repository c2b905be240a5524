"""The synthetic Kinect: noise statistics, quantisation, dropouts, seeding, noise off."""

from __future__ import annotations

import numpy as np
import pytest

import hrica
from hrica.exceptions import InvalidParameterError
from hrica.perception import DepthCamera
from hrica.scene import HUMAN, NONE, ROBOT, KinectNoise, Scene, SyntheticKinect, WalkToward


@pytest.fixture(scope="module")
def scene():
    return Scene.paper(hrica.load_robot("dia10_left"), [WalkToward()])


def test_axial_noise_grows_with_the_square_of_depth():
    noise = KinectNoise(disparity_step=0.0, grazing_start=np.pi / 2 - 1e-3,
                        grazing_end=np.pi / 2)  # fmt: skip
    rng = np.random.default_rng(0)
    for z in (1.0, 2.0, 3.5):
        depth = np.full((200, 200), z)
        out = noise.apply(depth, np.ones_like(depth), rng)
        assert np.std(out - z) == pytest.approx(1.425e-3 * z * z, rel=0.03)
        assert abs(np.mean(out - z)) < 3 * 1.425e-3 * z * z / 200


def test_quantised_depths_lie_on_the_disparity_lattice():
    noise = KinectNoise()
    rng = np.random.default_rng(1)
    depth = rng.uniform(0.8, 4.0, (100, 100))
    out = noise.apply(depth, np.ones_like(depth), rng)
    disp = noise.focal * noise.baseline / out[out > 0] / noise.disparity_step
    np.testing.assert_allclose(disp, np.round(disp), atol=1e-6)
    # the step is Δz ≈ z² Δδ / (f b): 46 mm at 4 m
    step = 4.0**2 * noise.disparity_step / (noise.focal * noise.baseline)
    assert step == pytest.approx(0.046, abs=0.001)


def test_grazing_surfaces_drop_out():
    noise = KinectNoise()
    rng = np.random.default_rng(2)
    depth = np.full((100, 100), 2.0)
    cos = np.cos(np.deg2rad(np.linspace(0, 89.9, 100)))[None, :].repeat(100, 0)
    out = noise.apply(depth, cos, rng)
    lost = (out == 0).mean(axis=0)
    angles = np.linspace(0, 89.9, 100)
    assert lost[angles < 70].max() == 0.0 and lost[angles > 85].min() == 1.0
    mid = (angles > 76) & (angles < 79)
    assert 0.3 < lost[mid].mean() < 0.7


def test_noise_off_gives_the_ray_cast_depth_in_range(scene):
    k = SyntheticKinect(noise=KinectNoise.off())
    f = k.render(scene, 3.0)
    cam = k.camera
    inside = np.isfinite(f.depth_true) & (f.depth_true >= cam.near) & (f.depth_true <= cam.far)
    np.testing.assert_array_equal(f.depth[inside], f.depth_true[inside])
    assert np.all(f.depth[~inside] == 0)
    assert np.count_nonzero(f.labels == ROBOT) > 1000 and np.count_nonzero(f.labels == HUMAN) > 500
    assert np.all(f.labels[~np.isfinite(f.depth_true)] == NONE)


def test_same_seed_same_frames(scene):
    a = SyntheticKinect(seed=7).render(scene, 2.0)
    b = SyntheticKinect(seed=7).render(scene, 2.0)
    c = SyntheticKinect(seed=8).render(scene, 2.0)
    np.testing.assert_array_equal(a.depth, b.depth)
    assert not np.array_equal(a.depth, c.depth)


def test_640x480_sees_the_same_scene_with_four_times_the_pixels(scene):
    lo = SyntheticKinect(DepthCamera.kinect_v1("320x240"), KinectNoise.off()).render(scene, 3.0)
    hi = SyntheticKinect(DepthCamera.kinect_v1("640x480"), KinectNoise.off()).render(scene, 3.0)
    for label in (ROBOT, HUMAN):
        ratio = np.count_nonzero(hi.labels == label) / np.count_nonzero(lo.labels == label)
        assert ratio == pytest.approx(4.0, rel=0.05)


def test_bad_noise_parameters_raise():
    with pytest.raises(InvalidParameterError):
        KinectNoise(axial=-1.0)
    with pytest.raises(InvalidParameterError, match="grazing"):
        KinectNoise(grazing_start=1.2, grazing_end=1.0)
