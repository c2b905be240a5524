"""The compiled kernels compute what the numpy paths compute (skipped without Numba)."""

from __future__ import annotations

import numpy as np
import pytest

import hrica
from hrica.perception import BodyFilter, DepthCamera, Perception, compiled_kernels
from hrica.perception._kernels import HAVE_NUMBA
from hrica.scene import KinectNoise, ReachArm, Scene, SyntheticKinect

pytestmark = pytest.mark.skipif(not HAVE_NUMBA, reason="numba is not installed")


@pytest.fixture(scope="module")
def data():
    robot = hrica.load_robot("dia10_left")
    reach = ReachArm(position=(1.2, -0.2), arm="left", target=(0.816, 0.656))
    cam = DepthCamera.kinect_v1("320x240")
    f = SyntheticKinect(cam, KinectNoise(), seed=1).render(Scene.paper(robot, [reach]), 1.6)
    return robot, cam, f


@pytest.fixture
def numpy_only():
    before = compiled_kernels()
    compiled_kernels(False)
    yield
    compiled_kernels(before)


def _with(flag, fn):
    before = compiled_kernels()
    compiled_kernels(flag)
    try:
        return fn()
    finally:
        compiled_kernels(before)


def test_back_projection_kernel_equals_numpy(data):
    _, cam, f = data
    d = f.depth.copy()
    d[0, :5] = np.nan
    d[1, :3] = -1.0
    d[2, :4] = 9.0
    a = _with(True, lambda: cam.back_project(d))
    b = _with(False, lambda: cam.back_project(d))
    np.testing.assert_array_equal(a.pixels, b.pixels)
    np.testing.assert_allclose(a.points, b.points, rtol=0, atol=1e-12)
    assert a[2:] == b[2:]


@pytest.mark.parametrize("method", ["spheres", "capsules", "exact"])
def test_classification_kernel_equals_the_brute_force_clearance(data, method):
    robot, cam, f = data
    pts = cam.back_project(f.depth).points
    bf = BodyFilter(robot, method, margin=0.03, lam=4)
    c = _with(False, lambda: bf.clearance(pts, f.q))
    robot_c, near_c = _with(True, lambda: bf.classify(pts, f.q, 0.6))
    np.testing.assert_array_equal(robot_c, c <= 0.03)
    np.testing.assert_array_equal(near_c, (c > 0.03) & (c <= 0.6))


def test_pipeline_gives_the_same_fates_with_and_without_kernels(data):
    robot, cam, f = data
    for method in ("spheres", "capsules", "exact"):
        a = _with(
            True, lambda m=method: Perception(robot, cam, method=m).process(f.depth, 1.6, f.q)
        )
        b = _with(
            False, lambda m=method: Perception(robot, cam, method=m).process(f.depth, 1.6, f.q)
        )
        np.testing.assert_array_equal(a.fate, b.fate)
        assert [len(o.points) for o in a.obstacles] == [len(o.points) for o in b.obstacles]


def test_switching_kernels_off_sticks(numpy_only):
    assert compiled_kernels() is False


def test_compiled_clustering_gives_the_same_partition():
    from hrica.perception import euclidean_clusters

    rng = np.random.default_rng(3)
    centres = rng.uniform(0, 2.0, (8, 3))
    pts = np.concatenate([c + rng.normal(0, 0.06, (300, 3)) for c in centres])
    for cell in (0.03, 0.05, 0.1):
        a = _with(True, lambda c=cell: euclidean_clusters(pts, c, min_points=5))
        b = _with(False, lambda c=cell: euclidean_clusters(pts, c, min_points=5))
        np.testing.assert_array_equal(a.sizes, b.sizes)
        # the same partition: a one-to-one map between the labels
        pairs = set(zip(a.labels.tolist(), b.labels.tolist(), strict=True))
        assert len(pairs) == len(set(a.labels.tolist())) == len(set(b.labels.tolist()))


def test_compiled_workspace_crop_equals_numpy(data):
    from hrica.perception import Workspace

    robot, cam, f = data
    pts = cam.back_project(f.depth).points
    ws = Workspace.of_robot(robot)
    a = _with(True, lambda: ws.indices(pts))
    b = _with(False, lambda: ws.indices(pts))
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(b, np.flatnonzero(ws.contains(pts)))
