"""Obstacles: sensed octrees and known shapes, meshes as convex hulls, bad input."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica.obstacles import Obstacle


def _mesh(points: np.ndarray) -> coal.BVHModelOBBRSS:
    from scipy.spatial import ConvexHull

    hull = ConvexHull(points)
    m = coal.BVHModelOBBRSS()
    m.beginModel(len(hull.simplices), len(points))
    m.addVertices(points)
    m.addTriangles(hull.simplices.astype(np.int64))
    m.endModel()
    return m


def test_mesh_obstacle_becomes_a_convex_hull_with_the_exact_distance(rng):
    pts = rng.normal(size=(200, 3)) * 0.1
    obs = Obstacle.from_mesh(_mesh(pts), pin.SE3(np.eye(3), np.array([1.0, 0.0, 0.0])))
    assert isinstance(obs.geometry, coal.Convex)
    probe = np.array([2.0, 0.3, -0.2])
    res = coal.DistanceResult()
    d = coal.distance(obs.geometry, obs.placement, coal.Sphere(1e-3),
                      pin.SE3(np.eye(3), probe), coal.DistanceRequest(), res)  # fmt: skip
    # the hull encloses the points: it is never farther than the closest point
    brute = np.min(np.linalg.norm(pts + np.array([1.0, 0, 0]) - probe, axis=1)) - 1e-3
    assert 0 < d <= brute + 1e-9
    assert d > brute - 0.1


def test_meshes_are_refused_as_shapes_with_advice():
    pts = np.random.default_rng(0).normal(size=(20, 3))
    with pytest.raises(hrica.InvalidParameterError, match="convex hull"):
        Obstacle.from_shape(_mesh(pts))


def test_points_obstacle_validates_its_input():
    with pytest.raises(hrica.InvalidParameterError, match=r"\(N, 3\)"):
        Obstacle.from_points(np.zeros((0, 3)))
    with pytest.raises(hrica.InvalidParameterError, match="NaN"):
        Obstacle.from_points(np.array([[0.0, 0.0, np.nan]]))
    with pytest.raises(hrica.InvalidParameterError, match="resolution"):
        Obstacle.from_points(np.zeros((3, 3)), resolution=0.0)
    obs = Obstacle.from_points(np.ones((5, 3)), velocity=[0.1, 0, 0])
    assert obs.is_sensed and obs.resolution == 0.02
    np.testing.assert_allclose(obs.centroid, [1, 1, 1])


def test_an_obstacle_without_a_coal_geometry_is_refused_before_it_reaches_coal():
    with pytest.raises(hrica.InvalidParameterError, match="Coal collision geometry"):
        Obstacle(None)  # type: ignore[arg-type]
    with pytest.raises(hrica.InvalidParameterError, match="SE3"):
        Obstacle(coal.Sphere(0.1), placement=np.eye(4))  # type: ignore[arg-type]
