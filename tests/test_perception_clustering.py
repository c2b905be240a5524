"""Euclidean clustering, velocity tracking and the obstacles built from clusters."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica.exceptions import InvalidParameterError
from hrica.perception import CentroidTracker, DepthCamera, Perception, euclidean_clusters
from hrica.scene import HUMAN, KinectNoise, ReachArm, Scene, SyntheticKinect


def _components(points, link):
    """Brute-force single linkage: connected components of the 'closer than link' graph."""
    n = len(points)
    d = np.linalg.norm(points[:, None] - points[None], axis=2) < link
    label = -np.ones(n, dtype=int)
    for s in range(n):
        if label[s] >= 0:
            continue
        stack, label[s] = [s], s
        while stack:
            i = stack.pop()
            for j in np.flatnonzero(d[i] & (label < 0)):
                label[j] = s
                stack.append(j)
    return label


@pytest.mark.parametrize("seed", range(4))
def test_voxel_clusters_sit_between_single_linkage_at_cell_and_at_2sqrt3_cell(seed):
    rng = np.random.default_rng(seed)
    centres = rng.uniform(0, 1.5, (6, 3))
    pts = np.concatenate([c + rng.normal(0, 0.05, (60, 3)) for c in centres])
    cell = 0.05
    cl = euclidean_clusters(pts, cell, min_points=1)
    fine = _components(pts, cell)  # closer than a cell → same or touching voxels
    coarse = _components(pts, 2 * np.sqrt(3) * cell)  # touching voxels are this close
    for lab in np.unique(fine):
        assert len(np.unique(cl.labels[fine == lab])) == 1
    for k in range(cl.count):
        assert len(np.unique(coarse[cl.labels == k])) == 1
    assert cl.sizes.sum() == len(pts) and np.all(np.diff(cl.sizes) <= 0)


def test_small_clusters_are_noise():
    rng = np.random.default_rng(0)
    big = rng.normal(0, 0.03, (200, 3))
    lone = np.array([[2.0, 2.0, 2.0], [2.01, 2.0, 2.0]])
    cl = euclidean_clusters(np.vstack([big, lone]), 0.05, min_points=10)
    assert cl.count == 1 and np.all(cl.labels[-2:] == -1) and np.all(cl.labels[:200] == 0)
    assert euclidean_clusters(np.zeros((0, 3))).count == 0
    with pytest.raises(InvalidParameterError):
        euclidean_clusters(np.full((3, 3), np.nan))
    with pytest.raises(InvalidParameterError):
        euclidean_clusters(np.zeros((3, 2)))


def test_clustering_separates_two_people_standing_half_a_metre_apart():
    robot = hrica.load_robot("dia10_left")
    # two people side by side, facing the robot, 0.5 m between their bodies' sides
    a = ReachArm(position=(1.9, -0.5), period=1e9)
    width = 2 * (0.21 + 0.055)  # shoulder half-width plus arm radius, both people
    b = ReachArm(position=(1.9, -0.5 + width + 0.5), period=1e9)
    scene = Scene(robot, [], [a, b])
    cam = DepthCamera.kinect_v1("320x240", pose=DepthCamera.paper_pose())
    cam = cam.aimed([3.6, -0.1, 1.2], [1.9, -0.1, 0.9])
    f = SyntheticKinect(cam, KinectNoise()).render(scene, 0.0)
    bp = cam.back_project(f.depth)
    hum = f.labels.reshape(-1)[bp.pixels] == HUMAN
    pts = bp.points[hum]
    cl = euclidean_clusters(pts, 0.05, min_points=30)
    side = pts[:, 1] > -0.5 + width / 2 + 0.25  # the truth: which person a point is on
    for k in range(cl.count):  # no cluster mixes the two people
        assert len(np.unique(side[cl.labels == k])) == 1
    # and each person is essentially one cluster (small fragments of a hand may split off)
    assert cl.count >= 2 and cl.sizes[:2].sum() >= 0.99 * len(pts)
    assert side[cl.labels == 0][0] != side[cl.labels == 1][0]


def test_tracker_recovers_constant_velocities_and_keeps_ids():
    tr = CentroidTracker(max_jump=0.3)
    v_true = np.array([[0.5, 0.0, 0.0], [0.0, -1.0, 0.2]])
    c0 = np.array([[1.0, 0.0, 1.0], [2.0, 1.0, 1.0]])
    v, ids0 = tr.update(c0, 0.0)
    assert np.all(v == 0)
    dt = 1 / 30
    v, ids1 = tr.update((c0 + v_true * dt)[::-1], dt)  # order changes between frames
    np.testing.assert_allclose(v, v_true[::-1])
    assert ids1.tolist() == ids0[::-1].tolist()
    v, ids2 = tr.update(np.array([[5.0, 5.0, 5.0]]), 2 * dt)  # too far: a new obstacle
    assert np.all(v == 0) and ids2[0] not in ids0


def test_octree_distance_never_exceeds_brute_force():
    rng = np.random.default_rng(2)
    pts = rng.normal([1.0, 0.0, 1.0], 0.1, (2000, 3))
    from hrica.obstacles import Obstacle

    ob = Obstacle.from_points(pts, 0.02)
    cap = coal.Capsule(0.05, 0.4)
    for _ in range(10):
        M = pin.SE3(pin.SE3.Random().rotation, rng.uniform([0.3, -0.5, 0.6], [0.5, 0.5, 1.4]))
        res = coal.DistanceResult()
        coal.distance(ob.geometry, coal.Transform3s(), cap, M, coal.DistanceRequest(), res)
        loc = (pts - M.translation) @ M.rotation
        z = np.clip(loc[:, 2], -0.2, 0.2)
        brute = np.min(np.hypot(np.hypot(loc[:, 0], loc[:, 1]), loc[:, 2] - z)) - 0.05
        assert res.min_distance <= brute + 1e-9
        assert res.min_distance >= brute - 0.02 * np.sqrt(3) - 1e-9


def test_pipeline_obstacles_carry_velocity_of_a_walking_person():
    from hrica.perception import Workspace
    from hrica.scene import KeyframedWalk

    robot = hrica.load_robot("dia10_left")
    w = KeyframedWalk([(0.0, 1.5, -0.8), (3.0, 1.5, 0.8)])  # across the view, in the open
    cam = DepthCamera.kinect_v1("320x240").aimed([3.8, 0.0, 1.0], [1.5, 0.0, 0.9])
    kin = SyntheticKinect(cam, KinectNoise.off())
    everything = Workspace(np.array([1.5, 0.0, 1.0]), 3.0, floor_z=0.05)
    per = Perception(robot, cam, eta_lim=5.0, workspace=everything)
    scene = Scene(robot, [], [w])
    for k in range(3):
        t = 1.5 + k / 30
        f = kin.render(scene, t)
        out = per.process(f.depth, t, f.q)
    person = out.obstacles[0]  # the largest cluster: the body (a swinging hand may split off)
    assert len(person.points) > 0.8 * out.kept.sum()
    v_true = w.centre_velocity(t)
    assert np.linalg.norm(v_true) > 0.5
    assert np.linalg.norm(person.velocity - v_true) < 0.25 * np.linalg.norm(v_true)


def test_octree_from_occupied_cells_equals_the_octree_of_all_points():
    """Same cells and same distances; only the occupancy probability of cells hit many times
    differs (more hits, higher probability), which distance queries do not use."""
    from hrica.perception.pipeline import octree_of

    rng = np.random.default_rng(4)
    pts = rng.normal([0.8, -0.3, 1.1], 0.3, (5000, 3))
    cap = coal.Capsule(0.05, 0.3)
    for res in (0.02, 0.05):
        full, cells = coal.makeOctree(pts, res), octree_of(pts, res)
        a, b = np.array(full.toBoxes()), np.array(cells.toBoxes())
        a = a[np.lexsort(a[:, :3].T)]
        b = b[np.lexsort(b[:, :3].T)]
        np.testing.assert_allclose(a[:, [0, 1, 2, 3]], b[:, [0, 1, 2, 3]], atol=1e-12)
        assert np.all(b[:, 4] > b[:, 5])  # every cell occupied (probability > threshold)
        for _ in range(5):
            M = pin.SE3(pin.SE3.Random().rotation, rng.uniform(-0.5, 2.0, 3))
            d = []
            for tree in (full, cells):
                res_ = coal.DistanceResult()
                coal.distance(tree, coal.Transform3s(), cap, M, coal.DistanceRequest(), res_)
                d.append(res_.min_distance)
            assert d[0] == pytest.approx(d[1], abs=1e-12)
