"""Geometry of the view: arrows, capsules, frusta, colours and cloud layers."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pinocchio as pin
import pytest

from hrica.exceptions import InvalidParameterError
from hrica.perception import PointFate
from hrica.viz import (
    CLOUD_LAYERS,
    arrow_mesh,
    capsule_mesh,
    cloud_labels,
    distance_colour,
    frustum_segments,
    split_cloud,
)
from hrica.viz.shapes import axis_frames, sphere_mesh


def _closed(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Every edge of the welded mesh (coincident vertices merged, degenerate faces dropped)
    belongs to exactly two triangles."""
    _, weld = np.unique(np.round(vertices, 9), axis=0, return_inverse=True)
    f = weld.reshape(-1)[faces]
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    edges: Counter[tuple[int, int]] = Counter()
    for tri in f:
        for i in range(3):
            a, b = int(tri[i]), int(tri[(i + 1) % 3])
            edges[(min(a, b), max(a, b))] += 1
    return all(c == 2 for c in edges.values())


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip((p - a) @ ab / max(ab @ ab, 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def test_axis_frames_are_rotations_whose_z_is_the_direction():
    rng = np.random.default_rng(1)
    d = rng.normal(size=(200, 3))
    d[:3] = np.eye(3)  # the axes themselves
    r = axis_frames(d)
    eye = np.broadcast_to(np.eye(3), r.shape)
    assert np.allclose(np.transpose(r, (0, 2, 1)) @ r, eye, atol=1e-12)
    assert np.allclose(np.linalg.det(r), 1.0)
    assert np.allclose(r[:, :, 2], d / np.linalg.norm(d, axis=1, keepdims=True))


def test_arrow_spans_tail_to_tip_within_its_head_radius():
    rng = np.random.default_rng(2)
    o = rng.normal(size=(5, 3))
    v = rng.normal(size=(5, 3)) * 0.3
    m = arrow_mesh(o, v, [1, 0, 0], shaft_radius=0.01, head_radius=0.03, head_length=0.05)
    per = len(m.vertices) // 5
    for k in range(5):
        verts = m.vertices[k * per : (k + 1) * per]
        axis = v[k] / np.linalg.norm(v[k])
        t = (verts - o[k]) @ axis
        assert t.min() == pytest.approx(0.0, abs=1e-12)
        assert t.max() == pytest.approx(np.linalg.norm(v[k]), rel=1e-12)
        assert _segment_distance(verts, o[k], o[k] + v[k]).max() <= 0.03 + 1e-12
        assert np.isclose(np.linalg.norm(verts - (o[k] + v[k]), axis=1), 0).any()  # the tip
    assert _closed(m.vertices, m.faces)  # closed surface
    assert np.all(m.colours == [1, 0, 0])


def test_short_arrow_is_a_scaled_head_and_zero_arrow_is_empty():
    m = arrow_mesh([0, 0, 0], [0, 0, 0.01], [0, 1, 0], head_length=0.05, head_radius=0.02)
    assert m.vertices[:, 2].max() == pytest.approx(0.01)
    assert np.abs(m.vertices[:, :2]).max() <= 0.02 * 0.01 / 0.05 + 1e-12
    empty = arrow_mesh([0, 0, 0], [0, 0, 0], [0, 1, 0])
    assert len(empty.vertices) == 0 and len(empty.faces) == 0


def test_capsule_vertices_lie_on_the_capsule_surface():
    a, b, r = np.array([0.1, -0.2, 0.5]), np.array([0.4, 0.3, 1.1]), 0.07
    m = capsule_mesh(a, b, r, [1, 1, 1])
    assert np.allclose(_segment_distance(m.vertices, a, b), r, atol=1e-12)
    assert _closed(m.vertices, m.faces)
    s = sphere_mesh([[0, 0, 0], [1, 0, 0]], [0.1, 0.2], [0, 0, 1])
    half = len(s.vertices) // 2
    assert np.allclose(np.linalg.norm(s.vertices[:half], axis=1), 0.1)
    assert np.allclose(np.linalg.norm(s.vertices[half:] - [1, 0, 0], axis=1), 0.2)


def test_frustum_corners_project_to_the_image_corners():
    rng = np.random.default_rng(3)
    pose = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
    fx, fy, w, h, depth = 525.0, 520.0, 640, 480, 2.5
    seg = frustum_segments(pose, fx, fy, w, h, depth)
    assert seg.shape == (16, 3)
    apex, corners = seg[0], seg[1:8:2]
    assert np.allclose(seg[0:8:2], pose.translation)
    local = (corners - pose.translation) @ pose.rotation  # world -> optical frame
    assert np.allclose(local[:, 2], depth)
    uv = np.stack(
        [fx * local[:, 0] / local[:, 2] + w / 2, fy * local[:, 1] / local[:, 2] + h / 2], 1
    )
    assert np.allclose(uv, [[0, 0], [w, 0], [w, h], [0, h]])
    assert np.allclose(seg[8::2], corners)  # the far rectangle starts at each corner
    assert np.allclose(seg[9::2], np.roll(corners, -1, axis=0))
    assert np.allclose(apex, pose.translation)


def test_frustum_of_an_off_centre_principal_point_projects_to_the_image_corners():
    """With (c_x, c_y) away from the image centre the far corners are the back-projections of
    the image corners: the perception camera's own projection (eqs 23–24 inverted) maps them
    to (0, 0), (w, 0), (w, h), (0, h); the image-centre frustum does not."""
    from hrica.perception import DepthCamera

    pose = pin.SE3(pin.rpy.rpyToMatrix(-np.pi / 2, 0.1, np.pi / 2), np.array([2.0, 0.3, 1.0]))
    cam = DepthCamera(320, 240, 285.0, 287.0, 139.5, 131.25, pose)
    seg = frustum_segments(pose, cam.fx, cam.fy, cam.width, cam.height, 2.0, cx=cam.cx, cy=cam.cy)
    corners = seg[1:8:2]
    proj = cam.project(corners)
    np.testing.assert_allclose(proj.depth, 2.0, atol=1e-12)
    np.testing.assert_allclose(proj.pixels, [[0, 0], [320, 0], [320, 240], [0, 240]], atol=1e-9)
    centred = frustum_segments(pose, cam.fx, cam.fy, cam.width, cam.height, 2.0)[1:8:2]
    assert not np.allclose(cam.project(centred).pixels, proj.pixels, atol=1.0)


def test_distance_colour_runs_green_to_red_and_rejects_nan():
    eta = 0.4
    d = np.array([-0.1, 0.0, 0.1, 0.2, 0.3, 0.4, 5.0, np.inf])
    c = distance_colour(d, eta)
    assert np.allclose(c[0], [1, 0, 0]) and np.allclose(c[1], [1, 0, 0])
    assert np.allclose(c[3], [1, 1, 0])
    assert np.allclose(c[5:], [0, 1, 0])
    assert np.all(np.diff(c[:, 0]) <= 0) and np.all(np.diff(c[:, 1]) >= 0)
    with pytest.raises(InvalidParameterError):
        distance_colour([np.nan], eta)
    with pytest.raises(InvalidParameterError):
        distance_colour([0.1], 0.0)


def test_split_cloud_is_a_partition_of_the_labelled_points():
    rng = np.random.default_rng(4)
    pts = rng.normal(size=(500, 3))
    labels = rng.choice([0, 1, 2, *(-f for f in PointFate if f != PointFate.KEPT)], size=500)
    layers = split_cloud(pts, labels)
    assert set(layers) == set(CLOUD_LAYERS)
    assert sum(len(p) for p, _ in layers.values()) == 500
    together = np.concatenate([p for p, _ in layers.values()])
    assert np.array_equal(np.unique(together, axis=0), np.unique(pts, axis=0))
    obstacle, ids = layers["obstacle"]
    assert np.array_equal(obstacle, pts[labels >= 0]) and np.array_equal(ids, labels[labels >= 0])
    assert np.array_equal(layers["robot"][0], pts[labels == -PointFate.ROBOT_REMOVED])
    far = np.isin(labels, [-PointFate.OUTSIDE_INFLUENCE, -PointFate.NOISE])
    assert np.array_equal(layers["outside_influence"][0], pts[far])


def test_the_viewer_layers_are_the_pipeline_fates():
    rng = np.random.default_rng(5)
    pts = rng.normal(size=(300, 3))
    fate = rng.choice(list(PointFate), size=300)
    cluster = np.where(fate == PointFate.KEPT, rng.integers(0, 3, 300), -1)
    layers = split_cloud(pts, cloud_labels(fate, cluster))
    for layer, fates in [
        ("obstacle", [PointFate.KEPT]),
        ("robot", [PointFate.ROBOT_REMOVED]),
        ("outside_workspace", [PointFate.OUTSIDE_WORKSPACE, PointFate.BACKGROUND]),
        ("outside_influence", [PointFate.OUTSIDE_INFLUENCE, PointFate.NOISE]),
    ]:
        assert np.array_equal(layers[layer][0], pts[np.isin(fate, fates)]), layer
    np.testing.assert_array_equal(layers["obstacle"][1], cluster[fate == PointFate.KEPT])
    with pytest.raises(InvalidParameterError, match="two"):
        cloud_labels(fate, cluster[:-1])


def test_one_fate_enum_for_perception_and_viewer_and_the_old_viewer_names_still_work():
    import hrica.perception
    import hrica.perception.pipeline
    import hrica.viz

    assert hrica.viz.PointFate is hrica.perception.PointFate
    assert hrica.perception.OUTSIDE_WORKSPACE is PointFate.OUTSIDE_WORKSPACE == 2
    assert list(PointFate) == [0, 1, 2, 3, 4, 5]
    assert hrica.perception.pipeline.NOISE is PointFate.NOISE
    for name, fate in [
        ("ROBOT", PointFate.ROBOT_REMOVED),
        ("OUTSIDE_WORKSPACE", PointFate.OUTSIDE_WORKSPACE),
        ("OUTSIDE_INFLUENCE", PointFate.OUTSIDE_INFLUENCE),
    ]:
        with pytest.warns(DeprecationWarning, match="PointFate"):
            assert getattr(hrica.viz, name) == -fate
    with pytest.raises(AttributeError):
        _ = hrica.viz.NO_SUCH_LABEL
    # the ground truth of a pixel is another enum, with its values of before
    from hrica.scene import LABEL_NAMES, ROBOT, PixelLabel

    assert ROBOT is PixelLabel.ROBOT == 1
    assert LABEL_NAMES == {0: "none", 1: "robot", 2: "human", 3: "environment"}


def test_split_cloud_rejects_unknown_labels_layers_and_shapes():
    pts = np.zeros((3, 3))
    with pytest.raises(InvalidParameterError, match="unknown labels"):
        split_cloud(pts, np.array([0, -7, 1]))
    with pytest.raises(InvalidParameterError, match="unknown cloud layers"):
        split_cloud({"humans": pts})
    with pytest.raises(InvalidParameterError, match="shape"):
        split_cloud(np.zeros((3, 2)), np.zeros(3, dtype=int))
    with pytest.raises(InvalidParameterError, match="integers"):
        split_cloud(pts, np.zeros(3))
    with pytest.raises(InvalidParameterError, match="non-finite"):
        split_cloud(np.full((3, 3), np.nan), np.zeros(3, dtype=int))
