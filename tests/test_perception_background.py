"""The static background of a depth camera and its minimum-range rule (issue 13)."""

from __future__ import annotations

import numpy as np
import pytest

from hrica.avoidance.link_distances import LinkDistanceCalculator
from hrica.exceptions import InvalidParameterError
from hrica.geometry import segment_distances
from hrica.perception import Background, DepthCamera, Perception, PointFate, Workspace, look_at
from hrica.runner.sensing import capsule_obstacle
from hrica.scene import Box, KinectNoise, Plane, Scene, SceneCapsule, SyntheticKinect
from hrica.scene.labels import ROBOT
from hrica.state import RobotState

DIAG = 0.02 * np.sqrt(3.0)
#: A wall 0.35 m behind the DIA10's base (x = −0.35 m), in range of its links.
WALL = Plane(np.array([1.0, 0.0, 0.0]), -0.35, "wall")


def _camera(x=2.4) -> DepthCamera:
    """A Kinect in front of the DIA10's forearm tip (at q_home), looking along −x."""
    return DepthCamera.kinect_v1(pose=look_at((x, 0.66, 1.34), (0.7, 0.66, 1.34)))


def _learned(robot, cam, env, q, noise=True, k=10, seed=3):
    """The background learned from k frames of the empty cell (the robot at q)."""
    kin = SyntheticKinect(cam, KinectNoise() if noise else KinectNoise.off(), seed=seed)
    frames = [kin.render(Scene(robot, env), 0.0, q).depth for _ in range(k)]
    return Background.learn(cam, frames, Perception(robot, cam, method="exact").body, q)


def _min_distance(robot, q, obstacles) -> float:
    d = LinkDistanceCalculator(robot, 0.6).compute(RobotState(robot, q), obstacles)
    return float(d.link_min_distances().min())


@pytest.mark.parametrize("noise", [False, True])
def test_a_wall_behind_the_arm_makes_no_obstacle_and_no_shadow_with_the_background(robot, noise):
    q = robot.q_home
    cam = _camera()
    bg = _learned(robot, cam, [WALL], q, noise)
    frame = SyntheticKinect(cam, KinectNoise() if noise else KinectNoise.off(), seed=11).render(
        Scene(robot, [WALL]), 0.0, q
    )
    kw = dict(method="exact", occlusion=True)
    without = Perception(robot, cam, **kw).process(frame.depth, 0.0, q)
    assert without.obstacles and _min_distance(robot, q, without.obstacles) < 0.4
    res = Perception(robot, cam, background=[bg], **kw).process(frame.depth, 0.0, q)
    assert res.obstacles == [] and len(res.shadow) == 0
    wall = frame.labels.reshape(-1)[res.pixels] == WALL.label
    wall &= res.fate != PointFate.OUTSIDE_WORKSPACE
    # every wall point in the workspace is background but the odd noise outlier (≤ 0.1 %)
    assert wall.sum() > 10_000 and np.mean(res.fate[wall] == PointFate.BACKGROUND) > 0.999
    # the frame's pixel counts are the raw frame's
    assert (res.n_invalid, res.n_no_measurement) == (without.n_invalid, without.n_no_measurement)


def test_a_person_in_front_of_the_wall_is_perceived_at_the_capsules_distance(robot):
    """A forearm-sized capsule 0.2 m in front of the arm: with the wall as background all
    its points are kept and lie on the capsule (within the depth noise); the perceived
    distance is no closer than the capsule's own (Coal) within a cell and no farther than its
    diameter more (the camera sees its front), and the same as in a room without the wall."""
    q = robot.q_home
    cam = _camera()
    bg = _learned(robot, cam, [WALL], q)
    a, b, r = np.array([1.15, 0.55, 1.30]), np.array([1.15, 0.80, 1.40]), 0.05
    person = SceneCapsule.human(a, b, r, "forearm")
    kin = SyntheticKinect(cam, KinectNoise(), seed=5)
    frame = kin.render(Scene(robot, [WALL, person]), 0.0, q)
    kw = dict(method="exact", workspace=Workspace.of_robot(robot, padding=0.6))
    res = Perception(robot, cam, background=[bg], **kw).process(frame.depth, 0.0, q)
    seen = frame.labels.reshape(-1)[res.pixels] == person.label
    assert seen.sum() > 100 and np.all(res.fate[seen] == PointFate.KEPT)
    assert not np.any(res.fate[~seen] == PointFate.KEPT)
    pts = res.points[res.kept]
    on_axis = segment_distances(pts[:, None], pts[:, None], a[None], b[None]).distance
    assert np.abs(on_axis - r).max() < 0.015
    true = _min_distance(robot, q, [capsule_obstacle(a, b, r)])  # the capsule itself
    perceived = _min_distance(robot, q, res.obstacles)
    assert 0.1 < true < 0.4
    assert true - DIAG <= perceived <= true + 2 * r + DIAG
    no_wall = kin.render(Scene(robot, [person]), 0.0, q)
    alone = Perception(robot, cam, **kw).process(no_wall.depth, 0.0, q)
    assert abs(_min_distance(robot, q, alone.obstacles) - perceived) <= DIAG


def test_a_robot_pixel_at_capture_never_becomes_background(robot):
    """What the arm hid at start-up is unknown: the wall seen there after the arm has gone
    is an obstacle point, not background (a person may stand where the arm was)."""
    q = robot.q_home
    cam = _camera()
    bg = _learned(robot, cam, [WALL], q)
    frame = SyntheticKinect(cam, KinectNoise.off()).render(Scene(robot, [WALL]), 0.0, q)
    hid = frame.labels.reshape(-1) == ROBOT
    assert hid.sum() > 500
    assert np.isnan(bg.depth[hid]).all() and not bg.stable[hid].any()
    gone = SyntheticKinect(cam, KinectNoise.off()).render(Scene(None, [WALL]), 0.0, q)
    res = Perception(robot, cam, method="exact", background=[bg]).process(gone.depth, 0.0, q)
    behind = hid[res.pixels]
    assert behind.sum() > 500
    assert not np.any(res.fate[behind] == PointFate.BACKGROUND)
    assert np.any(res.fate[behind] == PointFate.KEPT)


def test_something_nearer_than_the_minimum_range_is_an_obstacle_at_the_minimum_range(robot):
    """A person 0.5 m in front of a camera 1 m from the forearm reads 0 (the Kinect's range
    starts at 0.8 m): without the background nothing is perceived; with it the stable pixels
    of the hole read the minimum range, so the obstacle starts 0.8 m along those rays."""
    q = robot.q_home
    cam = _camera(x=1.9)
    bg = _learned(robot, cam, [WALL], q)
    near = SceneCapsule.human((1.4, 0.55, 1.2), (1.4, 0.75, 1.45), 0.12, "too near")
    frame = SyntheticKinect(cam, KinectNoise(), seed=8).render(Scene(robot, [WALL, near]), 0, q)
    hole = frame.labels.reshape(-1) == near.label
    assert hole.sum() > 2000 and np.all(frame.depth.reshape(-1)[hole] == 0)
    without = Perception(robot, cam, method="exact", occlusion=True).process(frame.depth, 0.0, q)
    assert not np.any(hole[without.pixels[without.kept]])
    res = Perception(robot, cam, method="exact", occlusion=True, background=[bg]).process(
        frame.depth, 0.0, q
    )
    kept = res.pixels[res.kept]
    assert hole[kept].all() and len(kept) > 1000
    z = cam.project(res.points[res.kept]).depth
    np.testing.assert_allclose(z, cam.near, atol=1e-9)
    assert _min_distance(robot, q, res.obstacles) < _min_distance(robot, q, without.obstacles)
    assert (res.n_invalid, res.n_no_measurement) == (without.n_invalid, without.n_no_measurement)


def test_sparse_dropouts_stay_free_and_a_dropout_burst_is_a_curtain(robot, rng):
    """5 % of the pixels lost at random fill no tile to half: no obstacle. 60 % lost (a
    fault) fill most tiles: obstacle points at the minimum range."""
    q = robot.q_home
    cam = _camera(x=1.9)
    bg = _learned(robot, cam, [WALL], q)
    frame = SyntheticKinect(cam, KinectNoise(), seed=9).render(Scene(robot, [WALL]), 0.0, q)
    pipeline = Perception(robot, cam, method="exact", occlusion=True, background=[bg])
    for share, obstacle in ((0.05, False), (0.6, True)):
        depth = frame.depth.copy()
        depth[rng.uniform(size=depth.shape) < share] = np.nan
        filled = bg.fill(cam, depth, None)
        assert (filled.n_invalid > 0) is obstacle
        res = pipeline.process(depth, 0.0, q)
        assert bool(res.obstacles) is obstacle


def test_a_background_beyond_the_range_less_its_tolerance_is_not_stable():
    cam = DepthCamera.kinect_v1(pose=look_at((0.0, 0.0, 1.0), (1.0, 0.0, 1.0)))
    depth = np.full(cam.shape, 3.9)  # 3.9 m + τ(3.9 m) = 4.04 m > far = 4 m
    depth[:, : cam.width // 2] = 2.0
    bg = Background.learn(cam, [depth])
    assert bg.stable.reshape(cam.shape)[:, : cam.width // 2].all()
    assert not bg.stable.reshape(cam.shape)[:, cam.width // 2 :].any()


def test_bad_background_arguments_raise(robot):
    cam = DepthCamera.kinect_v1()
    with pytest.raises(InvalidParameterError, match="one per camera"):
        Perception(robot, [cam, cam], background=[None])
    with pytest.raises(InvalidParameterError, match="frames"):
        Background.learn(cam, [])
    with pytest.raises(InvalidParameterError, match="tile"):
        Background(np.ones(4), np.ones(4, dtype=bool), tile=0)
    with pytest.raises(InvalidParameterError, match="same size"):
        Background(np.ones(4), np.ones(3, dtype=bool))
    with pytest.raises(InvalidParameterError, match="learn it with this camera"):
        Background(np.ones(4), np.ones(4, dtype=bool)).fill(cam, np.zeros(cam.shape), None)


def test_a_hole_filled_at_the_minimum_range_never_clears_another_cameras_shadow(robot):
    """Camera b, 0.5 m from a box, reads 0 there; camera a, farther out on the same side,
    sees the box and shades the space behind it. b's filled reading (0.8 m) does not count
    as having seen a's shadow cells free (the clearing ignores cells nearer than b's minimum
    range): those within 0.76 m of b stay, as without the background."""
    q = robot.q_home
    lo, hi = np.array([0.95, 0.20, 1.00]), np.array([1.15, 0.40, 1.20])
    room = [Plane(np.array([0.0, 0.0, 1.0]), 0.0, "floor"), WALL,
            Plane(np.array([0.0, 1.0, 0.0]), -1.6, "wall y")]  # fmt: skip
    a = DepthCamera.kinect_v1(pose=look_at((1.05, 2.0, 1.10), (1.05, -1.0, 1.10)))
    b = DepthCamera.kinect_v1(pose=look_at((1.05, 0.9, 1.10), (1.05, -1.0, 1.10)))
    bg = _learned(robot, b, room, q, noise=False, k=1)
    scene = Scene(robot, [*room, Box.from_bounds(lo, hi, "box")])
    views = [(SyntheticKinect(c, KinectNoise.off()).render(scene, 0.0, q).depth, 0.0)
             for c in (a, b)]  # fmt: skip
    assert np.count_nonzero(views[1][0] == 0) > 10_000  # the box: too near for b
    kw = dict(method="exact", occlusion=True, clear_pixel_margin=0)
    without = Perception(robot, [a, b], **kw).process_views(views, q)
    res = Perception(robot, [a, b], background=[None, bg], **kw).process_views(views, q)

    def near_b(s):  # a's shadow cells behind the box within 0.76 m of b
        s = s[(s[:, 1] < lo[1]) & (np.abs(s[:, 0] - 1.05) < 0.08) & (np.abs(s[:, 2] - 1.1) < 0.08)]
        return {tuple(c) for c in np.round(s[0.9 - s[:, 1] <= 0.76] / 0.01).astype(int)}

    assert len(near_b(without.shadow)) > 20 and near_b(without.shadow) <= near_b(res.shadow)
