"""The compiled kernels compute what the numpy paths compute (skipped without Numba)."""

from __future__ import annotations

import numpy as np
import pytest

import hrica
from hrica import fast
from hrica.perception import BodyFilter, DepthCamera, Perception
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
    with fast.disabled():
        yield


def _with(flag, fn):
    before = fast.enabled()
    fast.set_enabled(flag)
    try:
        return fn()
    finally:
        fast.set_enabled(before)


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
    assert fast.enabled() is False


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


def test_fused_back_projection_and_crop_equals_the_two_numpy_stages(data):
    from hrica.perception import Workspace

    robot, cam, f = data
    d = f.depth.copy()
    d[0, :5] = np.nan
    d[1, :3] = -1.0
    d[2, :4] = 9.0
    d[3, :6] = np.inf
    ws = Workspace.of_robot(robot)
    args = (d, ws.centre, ws.radius, ws.floor_z)
    bp_a, in_a, p_a = _with(True, lambda: cam.back_project_in_ball(*args))
    bp_b, in_b, p_b = _with(False, lambda: cam.back_project_in_ball(*args))
    ref = _with(False, lambda: cam.back_project(d))
    for bp in (bp_a, bp_b):
        np.testing.assert_array_equal(bp.pixels, ref.pixels)
        np.testing.assert_array_equal(bp.points, ref.points)
        assert bp[2:] == ref[2:]
    expected = np.flatnonzero(ws.contains(ref.points))
    assert 0 < len(expected) < len(ref.points)
    np.testing.assert_array_equal(in_a, expected)
    np.testing.assert_array_equal(in_b, expected)
    np.testing.assert_array_equal(p_a, ref.points[expected])
    np.testing.assert_array_equal(p_b, ref.points[expected])


def test_fused_back_projection_of_an_all_zero_frame_is_empty(data):
    _, cam, _ = data
    bp, inside, p_in = _with(True, lambda: cam.back_project_in_ball(
        np.zeros(cam.shape), np.zeros(3), 10.0))  # fmt: skip
    assert bp.points.shape == (0, 3) and inside.shape == (0,) and p_in.shape == (0, 3)
    assert bp.n_no_measurement == cam.width * cam.height


@pytest.mark.parametrize("method", ["spheres", "capsules", "exact"])
@pytest.mark.parametrize(("margin", "eta"), [(0.03, 0.6), (0.0, 0.2), (0.1, 0.05)])
def test_classification_kernel_on_scattered_points_equals_the_brute_force(method, margin, eta):
    """Random points around the arm in random order (the distance bounds carried from point
    to point then see large steps), margins at and above η."""
    robot = hrica.load_robot("dia10_left")
    bf = BodyFilter(robot, method, margin=margin, lam=3)
    caps = hrica.RobotState(robot, robot.q_home).capsules()
    rng = np.random.default_rng(7)
    ends = np.array([c.a for c in caps] + [c.b for c in caps])
    base = ends[rng.integers(0, len(ends), 4000)]
    pts = base + rng.normal(0.0, 0.15, base.shape)
    # and a smooth scan line that sweeps through the arm (small steps)
    s = np.linspace(0.0, 1.0, 3000)[:, None]
    pts = np.concatenate([pts, ends.min(0) - 0.2 + s * (ends.max(0) - ends.min(0) + 0.4)])
    c = _with(False, lambda: bf.clearance(pts, robot.q_home))
    robot_c, near_c = _with(True, lambda: bf.classify(pts, robot.q_home, eta))
    assert _with(True, lambda: bf.compiled)  # the kernel, not a numpy fallback, was tested
    np.testing.assert_array_equal(robot_c, c <= margin)
    np.testing.assert_array_equal(near_c, (c > margin) & (c <= eta))
    assert robot_c.any() and (~robot_c).any()


def test_compiled_octree_cells_equal_the_numpy_cells():
    from hrica.perception import pipeline

    rng = np.random.default_rng(5)
    pts = rng.normal([0.8, -0.3, 1.1], 0.3, (4000, 3))
    pts[:10] = np.round(pts[:10] / 0.02) * 0.02  # points exactly on cell faces
    for res in (0.02, 0.05):
        a = _with(True, lambda r=res: pipeline.octree_of(pts, r))
        b = _with(False, lambda r=res: pipeline.octree_of(pts, r))
        np.testing.assert_array_equal(np.array(a.toBoxes()), np.array(b.toBoxes()))


def test_compiled_octree_falls_back_for_a_sparse_huge_grid(monkeypatch):
    from hrica.perception import pipeline

    pts = np.array([[0.0, 0.0, 0.0], [100.0, 50.0, 20.0], [100.01, 50.0, 20.0]])
    monkeypatch.setattr(pipeline, "_DENSE_OCTREE_CELLS", 1000)
    a = _with(True, lambda: pipeline.octree_of(pts, 0.02))
    b = _with(False, lambda: pipeline.octree_of(pts, 0.02))
    np.testing.assert_array_equal(np.array(a.toBoxes()), np.array(b.toBoxes()))
    assert len(a.toBoxes()) == 2


def test_compiled_clustering_labels_equal_numpy_and_reject_nan():
    from hrica.exceptions import InvalidParameterError
    from hrica.perception import euclidean_clusters

    rng = np.random.default_rng(9)
    pts = np.concatenate(
        [rng.normal(c, 0.05, (200, 3)) for c in ([0, 0, 1], [0.5, 0, 1], [3, 3, 3])]
    )
    a = _with(True, lambda: euclidean_clusters(pts, 0.05, 20))
    b = _with(False, lambda: euclidean_clusters(pts, 0.05, 20))
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.sizes, b.sizes)
    bad = pts.copy()
    bad[17, 1] = np.nan
    with pytest.raises(InvalidParameterError, match="NaN"):
        _with(True, lambda: euclidean_clusters(bad, 0.05, 20))
