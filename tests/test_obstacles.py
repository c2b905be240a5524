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


# ---------------------------------------------------------------- issue 14: fail loud
from hrica.control.avoidance import AvoidanceController  # noqa: E402
from hrica.exceptions import ArgumentTypeError, InvalidObstacleError  # noqa: E402
from hrica.references import ConstantPose  # noqa: E402

_NAN = float("nan")


def _at(p) -> pin.SE3:
    return pin.SE3(np.eye(3), np.array(p, dtype=float))


@pytest.mark.parametrize(
    "shape, p, what",
    [
        (lambda: coal.Sphere(0.1), [_NAN, 0.7, 1.3], "placement must be finite"),
        (lambda: coal.Sphere(_NAN), [0.5, 0.7, 1.3], "radius"),
        (lambda: coal.Sphere(-1.0), [0.5, 0.7, 1.3], "radius"),
        (lambda: coal.Sphere(0.0), [0.5, 0.7, 1.3], "radius"),
        (lambda: coal.Box(0.1, -0.2, 0.1), [0.5, 0.7, 1.3], "half sides"),
        (lambda: coal.Capsule(0.1, float("inf")), [0.5, 0.7, 1.3], "half length"),
        (lambda: coal.Ellipsoid(0.1, 0.1, _NAN), [0.5, 0.7, 1.3], "radii"),
        (lambda: coal.Sphere(0.1), [float("inf"), 0.7, 1.3], "placement must be finite"),
    ],
)
def test_an_unmeasurable_known_shape_is_refused_at_construction(shape, p, what):
    # before issue 14 these gave min_distance inf and f_r = 0: the avoidance silently off
    with pytest.raises(InvalidObstacleError, match=what):
        Obstacle.from_shape(shape(), _at(p))


def test_a_placement_that_is_not_an_se3_is_refused_with_the_way_to_write_it():
    with pytest.raises(InvalidObstacleError, match=r"pin.SE3\(np.eye\(3\), np.array\(p\)\)"):
        Obstacle.from_shape(coal.Sphere(0.1), [1, 2, 3])  # type: ignore[arg-type]
    R = np.diag([1.0, 1.0, 2.0])  # pin.SE3 accepts any 3x3 matrix
    with pytest.raises(InvalidObstacleError, match="rotation"):
        Obstacle.from_shape(coal.Sphere(0.1), pin.SE3(R, np.zeros(3)))


def test_an_octree_without_occupied_cells_is_refused():
    octree = coal.makeOctree(np.ones((5, 3)), 0.05)
    octree.setOccupancyThres(1.0)  # every cell now reads as free: Coal finds nothing
    with pytest.raises(InvalidObstacleError, match="no occupied cells"):
        Obstacle(octree)


def test_an_unknown_geometry_kind_is_refused_with_the_valid_kinds():
    hf = coal.HeightFieldAABB(1.0, 1.0, np.zeros((3, 3)), 0.0)
    with pytest.raises(InvalidObstacleError, match="valid kinds: OcTree, Sphere"):
        Obstacle(hf)


def test_a_nan_stamp_or_velocity_is_refused():
    with pytest.raises(InvalidObstacleError, match="stamp"):
        Obstacle.from_shape(coal.Sphere(0.1), stamp=_NAN)
    with pytest.raises(hrica.HricaError, match="velocity"):
        Obstacle.from_shape(coal.Sphere(0.1), velocity=[0.0, _NAN, 0.0])


@pytest.fixture()
def loop(dia10_left):
    state = hrica.RobotState(dia10_left)
    return AvoidanceController(dia10_left), state, ConstantPose([0.8, 0.6, 1.3]).sample(0.0)


def test_a_valid_sphere_near_the_arm_repels_it(loop):
    ctrl, state, ref = loop
    step = ctrl.step(state, ref, [Obstacle.from_shape(coal.Sphere(0.1), _at([0.5, 0.7, 1.3]))])
    assert step.min_distance < 0.0  # the reference case of issue 14: −0.09 m here
    assert np.linalg.norm(step.repulsion.f_r) > 0.3


@pytest.mark.parametrize(
    "mutate, what",
    [
        (lambda o: setattr(o.geometry, "radius", _NAN), "radius"),
        (lambda o: setattr(o.geometry, "radius", -1.0), "radius"),
        (lambda o: o.placement.translation.__setitem__(0, _NAN), "placement"),
        (lambda o: setattr(o, "placement", _at([_NAN, 0, 0])), "placement"),
        (lambda o: setattr(o, "geometry", coal.Sphere(_NAN)), "radius"),
        (lambda o: o.velocity.__setitem__(1, np.inf), "velocity"),
    ],
)
def test_a_shape_mutated_after_construction_cannot_vanish_from_the_controller(loop, mutate, what):
    ctrl, state, ref = loop
    obs = Obstacle.from_shape(coal.Sphere(0.1), _at([0.5, 0.7, 1.3]), label="ball")
    obs.velocity = np.zeros(3)
    ctrl.step(state, ref, [obs])
    mutate(obs)
    with pytest.raises(InvalidObstacleError, match=what) as info:
        ctrl.step(state, ref, [obs])
    assert "obstacles[0]" in str(info.value) and "ball" in str(info.value)


def test_an_octree_emptied_after_construction_cannot_vanish_from_the_controller(loop, rng):
    ctrl, state, ref = loop
    obs = Obstacle.from_points(np.array([0.5, 0.7, 1.3]) + 0.05 * rng.normal(size=(50, 3)))
    assert ctrl.step(state, ref, [obs]).min_distance < 0.6
    obs.geometry.setOccupancyThres(1.0)
    with pytest.raises(InvalidObstacleError, match="no occupied cells"):
        ctrl.step(state, ref, [obs])


def test_an_octree_whose_threshold_changed_at_all_is_refused_by_the_controller(loop, rng):
    # at 0.6 some of makeOctree's cells (occupancy ≈ 0.7 per hit) may already read as free
    ctrl, state, ref = loop
    obs = Obstacle.from_points(np.array([0.5, 0.7, 1.3]) + 0.05 * rng.normal(size=(50, 3)))
    ctrl.step(state, ref, [obs])
    obs.geometry.setOccupancyThres(0.6)
    with pytest.raises(InvalidObstacleError, match="changed after construction"):
        ctrl.step(state, ref, [obs])


def test_the_controller_says_to_sample_a_reference_object(loop, dia10_left):
    ctrl, state, _ = loop
    with pytest.raises(ArgumentTypeError, match=r"reference.sample\(t\)"):
        ctrl.step(state, ConstantPose([0.8, 0.6, 1.3]))  # type: ignore[arg-type]
    with pytest.raises(ArgumentTypeError, match=r"reference.sample\(t\)"):
        ctrl.kinematic.step(state, ConstantPose([0.8, 0.6, 1.3]))  # type: ignore[arg-type]


def test_the_controller_says_to_make_a_state_from_a_robot(loop, dia10_left):
    ctrl, _, ref = loop
    with pytest.raises(ArgumentTypeError, match=r"hrica.RobotState\(robot\)"):
        ctrl.step(dia10_left, ref)  # type: ignore[arg-type]
    with pytest.raises(ArgumentTypeError, match=r"state.update\(q\)"):
        ctrl.kinematic.step(dia10_left.q_home, ref)  # type: ignore[arg-type]


def test_the_controller_refuses_a_state_of_another_robot(loop, panda):
    ctrl, _, ref = loop
    with pytest.raises(hrica.InvalidParameterError, match=r"'panda'.*'dia10_left'"):
        ctrl.step(hrica.RobotState(panda), ref)


def test_the_controller_refuses_obstacles_that_are_not_obstacles(loop):
    ctrl, state, ref = loop
    with pytest.raises(InvalidObstacleError, match=r"obstacles\[1\] must be"):
        ctrl.step(state, ref, [Obstacle.from_shape(coal.Sphere(0.1)), coal.Sphere(0.1)])
    with pytest.raises(ArgumentTypeError, match="sequence"):
        ctrl.step(state, ref, Obstacle.from_shape(coal.Sphere(0.1)))  # type: ignore[arg-type]
