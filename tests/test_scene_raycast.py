"""Ray casting: hits against an independent check, depth = z_d, labels, pixel windows."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from hrica.exceptions import InvalidParameterError
from hrica.perception import DepthCamera, look_at
from hrica.scene import (
    ENVIRONMENT,
    HUMAN,
    NONE,
    ROBOT,
    Box,
    Plane,
    SceneCapsule,
    pixel_window,
    raycast,
)


def _seg_dist(p, a, b):
    ba = b - a
    s = np.clip((p - a) @ ba / max(ba @ ba, 1e-300), 0, 1)
    return np.linalg.norm(p - (a + s[:, None] * ba), axis=1)


def _camera(w=64, h=48):
    return DepthCamera(w, h, 50.0, 50.0, w / 2 - 0.5, h / 2 - 0.5,
                       look_at([3.0, 0.2, 1.0], [0.0, 0.0, 1.0]), 0.1, 10.0)  # fmt: skip


@pytest.mark.parametrize("seed", range(3))
def test_capsule_first_hit_lies_on_the_surface_and_nothing_is_hit_before(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.uniform(-0.5, 0.5, 3), rng.uniform(-0.5, 0.5, 3)
    cap = SceneCapsule(a, b, rng.uniform(0.05, 0.3))
    o = np.array([3.0, 0.3, -0.2])
    target = a + rng.uniform(0, 1, (800, 1)) * (b - a) + rng.normal(0, 0.3, (800, 3))
    d = (target - o) * rng.uniform(0.3, 2.0, (800, 1))  # not normalised on purpose
    t = cap.first_hit(o, d, np.einsum("ij,ij->i", d, d))
    hit = np.isfinite(t)
    assert 0.05 < hit.mean() < 1.0
    p = o + t[hit, None] * d[hit]
    np.testing.assert_allclose(_seg_dist(p, a, b), cap.radius, atol=1e-9)
    # brute force: march each ray; no sample before t is inside, the misses never enter
    s = np.linspace(0, 1, 250)[None, :, None]
    for rows, tmax in ((hit, t[hit]), (~hit, np.full((~hit).sum(), 3.0))):
        samples = o + s * tmax[:, None, None] * d[rows][:, None, :] * 0.999
        dist = _seg_dist(samples.reshape(-1, 3), a, b)
        assert dist.min() > cap.radius - 1e-9


def test_sphere_is_a_capsule_with_equal_ends():
    c = np.array([0.0, 0.0, 1.0])
    sph = SceneCapsule(c, c, 0.2)
    o = np.array([2.0, 0.0, 1.0])
    d = np.array([[-1.0, 0.0, 0.0], [-1.0, 0.5, 0.0]])
    t = sph.first_hit(o, d, np.einsum("ij,ij->i", d, d))
    assert t[0] == pytest.approx(1.8) and np.isinf(t[1])


def test_box_and_plane_hits():
    box = Box.from_bounds((-0.5, -0.5, 0.0), (0.5, 0.5, 1.0))
    o = np.array([3.0, 0.0, 0.5])
    d = np.array([[-1.0, 0.0, 0.0], [-1.0, 0.0, 0.5], [1.0, 0.0, 0.0]])
    t = box.first_hit(o, d, np.einsum("ij,ij->i", d, d))
    assert t[0] == pytest.approx(2.5) and np.isinf(t[1]) and np.isinf(t[2])
    n = box.normals(o + t[:1, None] * d[:1])
    np.testing.assert_allclose(n, [[1.0, 0.0, 0.0]])
    rot = Box(pin.SE3(pin.utils.rotate("z", np.pi / 4), np.zeros(3)), np.array([0.5, 0.5, 0.5]))
    t = rot.first_hit(np.array([3.0, 0.0, 0.0]), d[:1], np.ones(1))
    assert t[0] == pytest.approx(3.0 - 0.5 * np.sqrt(2))
    floor = Plane(np.array([0.0, 0.0, 1.0]), 0.0)
    t = floor.first_hit(o, d, np.einsum("ij,ij->i", d, d))
    assert np.isinf(t[0]) and np.isinf(t[1])
    t = floor.first_hit(o, np.array([[-1.0, 0.0, -0.5]]), np.ones(1))
    assert t[0] == pytest.approx(1.0)


def test_raycast_depth_is_the_camera_z_of_the_hit_and_labels_follow_the_primitive():
    cam = _camera()
    robot = SceneCapsule.robot([0.0, -0.3, 1.0], [0.0, 0.3, 1.2], 0.15, "link")
    human = SceneCapsule.human([1.0, 0.6, 0.2], [1.0, 0.6, 1.6], 0.15, "body")
    prims = [robot, human, Plane(np.array([1.0, 0.0, 0.0]), -1.0, "wall", ENVIRONMENT)]
    rc = raycast(cam, prims)
    pts_cam = cam.rays.reshape(48, 64, 3) * rc.depth[..., None]
    world = pts_cam.reshape(-1, 3) @ cam.pose.rotation.T + cam.pose.translation
    lab = rc.labels.reshape(-1)
    for label, cap in ((ROBOT, robot), (HUMAN, human)):
        sel = lab == label
        assert sel.sum() > 20
        np.testing.assert_allclose(_seg_dist(world[sel], cap.a, cap.b), cap.radius, atol=1e-9)
    wall = lab == ENVIRONMENT
    np.testing.assert_allclose(world[wall, 0], -1.0, atol=1e-9)
    assert np.all(rc.primitive.reshape(-1)[lab == ROBOT] == 0)
    assert np.all(rc.cos_incidence[rc.labels != NONE] > 0)
    assert np.all(rc.cos_incidence <= 1 + 1e-12)


def test_raycast_windowing_equals_testing_every_pixel():
    cam = _camera()
    prims = [SceneCapsule.robot([0.0, -0.3, 1.0], [0.3, 0.3, 1.2], 0.1, "l"),
             Box.from_bounds((0.5, -0.8, 0.0), (0.9, -0.4, 0.8), "table")]  # fmt: skip
    rc = raycast(cam, prims)
    d = cam.rays_base
    t = np.min([p.first_hit(cam.pose.translation, d, cam.ray_norms2) for p in prims], axis=0)
    np.testing.assert_allclose(rc.depth.reshape(-1), t)


def test_pixel_window_contains_the_projection_of_the_box():
    cam = _camera()
    lo, hi = np.array([0.0, -0.2, 0.8]), np.array([0.4, 0.3, 1.3])
    v0, v1, u0, u1 = pixel_window(cam, lo, hi)
    rng = np.random.default_rng(0)
    pix = cam.project(rng.uniform(lo, hi, (500, 3))).pixels
    inside = (pix[:, 0] >= 0) & (pix[:, 0] <= cam.width - 1)
    inside &= (pix[:, 1] >= 0) & (pix[:, 1] <= cam.height - 1)
    assert np.all(pix[inside, 0] >= u0 - 0.5) and np.all(pix[inside, 0] <= u1 - 0.5)
    assert np.all(pix[inside, 1] >= v0 - 0.5) and np.all(pix[inside, 1] <= v1 - 0.5)
    assert pixel_window(cam, np.array([5.0, -1, 0]), np.array([6.0, 1, 2])) is None


def test_invalid_primitives_raise():
    with pytest.raises(InvalidParameterError):
        SceneCapsule(np.zeros(3), np.ones(3), -0.1)
    with pytest.raises(InvalidParameterError):
        Box.from_bounds((0, 0, 0), (0, 1, 1))
    with pytest.raises(InvalidParameterError):
        Plane(np.zeros(3), 0.0)
    with pytest.raises(InvalidParameterError, match="label"):
        SceneCapsule(np.zeros(3), np.ones(3), 0.1, "x", 7)
