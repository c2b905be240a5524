"""Body filters, crops and the capture-time self-filter on synthetic frames with truth labels."""

from __future__ import annotations

import numpy as np
import pytest

import hrica
from hrica.exceptions import ConfigurationError, InvalidParameterError
from hrica.perception import (
    FILTER_METHODS,
    BodyFilter,
    DepthCamera,
    JointHistory,
    Workspace,
    link_spheres,
)
from hrica.scene import HUMAN, ROBOT, KinectNoise, ReachArm, Scene, SyntheticKinect


@pytest.fixture(scope="module")
def frame(robot):
    """A noise-free 320×240 frame of a person reaching toward the robot."""
    reach = ReachArm(position=(1.2, -0.2), arm="left", target=(0.816, 0.656))
    scene = Scene.paper(robot, [reach])
    cam = DepthCamera.kinect_v1("320x240")
    f = SyntheticKinect(cam, KinectNoise.off()).render(scene, 1.6)
    bp = cam.back_project(f.depth)
    return f, bp, scene.human_capsules(1.6)[0]


def _seg_dist(p, a, b):
    ba = b - a
    s = np.clip((p - a) @ ba / max(ba @ ba, 1e-300), 0, 1)
    return np.linalg.norm(p - (a + s[:, None] * ba), axis=1)


def _true_clearance(points, robot, q):
    st = hrica.RobotState(robot, q)
    return np.min([_seg_dist(points, c.a, c.b) - c.radius for c in st.capsules()], axis=0)


@pytest.mark.parametrize("method", ["spheres", "capsules", "cylinders", "exact"])
def test_each_filter_removes_robot_points_and_keeps_human_points_beyond_its_margin(
    robot, frame, method
):
    f, bp, _ = frame
    lab = f.labels.reshape(-1)[bp.pixels]
    bf = BodyFilter(robot, method, margin=0.03, lam=4)
    removed = bf.robot_mask(bp.points, f.q)
    rob, hum = lab == ROBOT, lab == HUMAN
    assert rob.sum() > 5000 and hum.sum() > 2000
    assert removed[rob].mean() >= 0.999
    # human points farther than the filter's padded elements reach beyond the true capsules
    el = bf.elements(f.q)
    excess = max(0.0, float(np.max(el.radius - robot_radius_of(el, robot, f.q))))
    if method == "cylinders":  # the enclosing cylinder's rims reach beyond the capsule
        excess = float(np.max(el.radius)) * (np.sqrt(2.0) - 1.0)
    far = hum & (_true_clearance(bp.points, robot, f.q) > bf.margin + excess)
    assert far.sum() > 1000
    assert (~removed[far]).mean() >= 0.99
    # and the person really comes close: some human points are within 0.3 m of the robot
    assert np.any(_true_clearance(bp.points[hum], robot, f.q) < 0.3)


def robot_radius_of(el, robot, q):
    """The link radius r of the capsule each element covers."""
    caps = hrica.RobotState(robot, q).capsules()
    return np.array([caps[i].radius for i in el.link])


def test_sphere_elements_are_the_papers_spheres_with_step6_offsets(robot):
    q = robot.q_home
    el = BodyFilter(robot, "spheres", margin=0.02, lam=3).elements(q)
    caps = hrica.RobotState(robot, q).capsules()
    for i, c in enumerate(caps):
        mine = el.link == i
        if c.length == 0:
            continue
        ls = link_spheres(c.a, c.b, c.radius, 3)
        np.testing.assert_allclose(el.a[mine], ls.centres)
        np.testing.assert_allclose(el.offsets[mine], ls.radius + 0.02)
    cap_el = BodyFilter(robot, "capsules", margin=0.02).elements(q)
    np.testing.assert_allclose(cap_el.offsets, [c.radius + 0.02 for c in caps])
    assert np.all(BodyFilter(robot, "exact", margin=0.02).elements(q).offsets == 0.02)


def test_exact_coal_geometry_matches_capsules_for_the_dia10(robot, frame):
    f, bp, _ = frame
    a = BodyFilter(robot, "exact").clearance(bp.points, f.q)
    b = BodyFilter(robot, "capsules").clearance(bp.points, f.q)
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_capsule_clearance_equals_brute_force(robot):
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.lower, robot.upper)
    pts = rng.uniform([-0.5, -1.0, 0.0], [1.5, 1.5, 2.0], (3000, 3))
    c = BodyFilter(robot, "capsules").clearance(pts, q)
    np.testing.assert_allclose(c, _true_clearance(pts, robot, q), atol=1e-12)


def test_tile_grouping_gives_the_same_classification(robot, frame):
    from hrica import fast

    f, bp, _ = frame
    with fast.disabled():  # the numpy path is the one that uses the groups
        _check_tiles(robot, f, bp)


def _check_tiles(robot, f, bp):
    for method in ("spheres", "capsules", "exact", "cylinders"):
        bf = BodyFilter(robot, method)
        v, u = np.divmod(bp.pixels, 320)
        groups = (v // 4) * 81 + u // 4
        r0, n0 = bf.classify(bp.points, f.q, 0.6)
        r1, n1 = bf.classify(bp.points, f.q, 0.6, groups)
        np.testing.assert_array_equal(r0, r1)
        np.testing.assert_array_equal(n0, n1)


def test_influence_crop_keeps_exactly_the_points_within_eta_lim(robot, frame):
    f, bp, _ = frame
    bf = BodyFilter(robot, "capsules", margin=0.03)
    robot_pts, near = bf.classify(bp.points, f.q, 0.6)
    c = _true_clearance(bp.points, robot, f.q)
    np.testing.assert_array_equal(near, (c > 0.03) & (c <= 0.6))
    np.testing.assert_array_equal(robot_pts, c <= 0.03)


@pytest.mark.parametrize("name", ["dia10_left", "panda"])
def test_workspace_contains_the_robot_at_any_configuration(name):
    robot = hrica.load_robot(name)
    ws = Workspace.of_robot(robot, padding=0.0, floor_z=-np.inf)
    rng = np.random.default_rng(5)
    worst = 0.0
    for q in rng.uniform(robot.lower, robot.upper, (150, robot.nq)):
        for c in hrica.RobotState(robot, q).capsules():
            ends = np.array([c.a, c.b])
            far = float(np.max(np.linalg.norm(ends - ws.centre, axis=1))) + c.radius
            assert far <= ws.radius + 1e-9
            worst = max(worst, far)
    assert worst > 0.8 * ws.radius  # the bound is not absurdly loose


def test_workspace_crop_drops_far_points_and_the_floor(robot):
    ws = Workspace.of_robot(robot, padding=0.0, floor_z=-np.inf)
    assert not ws.contains(np.array([[5.0, 0.0, 1.0]]))[0]
    floor = Workspace.of_robot(robot, floor_z=0.05)
    assert not floor.contains(np.array([[0.5, 0.0, 0.01]]))[0]


def test_capture_time_alignment_removes_the_ghost_of_a_moving_arm(robot):
    """Joints at 1 rad/s; the frame at t = 0.5 s is processed two frames (67 ms) later."""
    scene = Scene.paper(robot, [])
    cam = DepthCamera.kinect_v1("320x240")
    kin = SyntheticKinect(cam, KinectNoise.off())
    q0 = robot.q_home.copy()
    qdot = np.zeros(robot.nq)
    qdot[:] = 1.0  # every joint at 1 rad/s
    hist = JointHistory(robot.nq)
    for t in np.arange(0.0, 0.5 + 2 / 30, 0.002):  # 500 Hz joint stream
        hist.append(t, q0 + qdot * t)
    f = kin.render(scene, 0.5, q0 + qdot * 0.5)
    bp = cam.back_project(f.depth)
    rob = f.labels.reshape(-1)[bp.pixels] == ROBOT
    bf = BodyFilter(robot, "capsules", margin=0.03)
    aligned = bf.robot_mask(bp.points, hist.at(0.5))
    latest = bf.robot_mask(bp.points, hist.latest())
    assert aligned[rob].mean() >= 0.999
    assert (~latest[rob]).sum() > 100  # ghost points of the arm leak through


def test_joint_history_interpolates_linearly_and_wraps(robot):
    h = JointHistory(2, capacity=4)
    with pytest.raises(ConfigurationError, match="empty"):
        h.at(0.0)
    for t in range(6):
        h.append(float(t), [t, -2 * t])
    assert len(h) == 4
    np.testing.assert_allclose(h.at(3.25), [3.25, -6.5])
    np.testing.assert_allclose(h.at(0.0), [2.0, -4.0])  # oldest kept sample
    np.testing.assert_allclose(h.at(9.0), [5.0, -10.0])
    with pytest.raises(InvalidParameterError, match="time order"):
        h.append(1.0, [0, 0])
    with pytest.raises(ConfigurationError):
        h.append(7.0, [0, 0, 0])


def test_bad_filter_arguments_raise(robot):
    assert set(FILTER_METHODS) >= {"spheres", "capsules", "exact"}
    with pytest.raises(InvalidParameterError, match="valid"):
        BodyFilter(robot, "voxels")
    with pytest.raises(InvalidParameterError):
        BodyFilter(robot, "spheres", margin=-0.1)
    with pytest.raises(InvalidParameterError):
        BodyFilter(robot, "spheres", lam=0)
