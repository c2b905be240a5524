"""Occlusion-aware obstacles and several depth cameras (issue 13)."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

from hrica import fast
from hrica.avoidance.link_distances import LinkDistanceCalculator
from hrica.exceptions import InvalidParameterError
from hrica.perception import (
    KEPT,
    DepthCamera,
    Perception,
    Workspace,
    cell_centres,
    look_at,
    seen_free,
    shadow_cells,
)
from hrica.scene import (
    Box,
    KinectNoise,
    Plane,
    Scene,
    SceneCapsule,
    SyntheticCameras,
    SyntheticKinect,
    camera_presets,
)
from hrica.state import RobotState

RES = 0.02
DIAG = RES * np.sqrt(3.0)


@pytest.fixture()
def kernels():
    """Restore the compiled-paths switch after a test that flips it."""
    before = fast.enabled()
    yield
    fast.set_enabled(before)


def _segment_samples(points, origin, depth, step=1e-3):
    """Dense samples of the shadow segments p + t û, t ∈ [0, depth] (brute force)."""
    u = points - origin
    u /= np.linalg.norm(u, axis=1)[:, None]
    t = np.arange(0.0, depth + step / 2, step)
    return (points[:, None, :] + t[None, :, None] * u[:, None, :]).reshape(-1, 3)


def test_shadow_cells_hold_every_point_of_every_segment_and_no_more(rng):
    pts = rng.uniform(-0.3, 0.3, (60, 3)) + np.array([1.0, 0.2, 1.0])
    origin = np.array([2.5, 0.1, 1.2])
    cells = shadow_cells(pts, origin, 0.3, RES)
    have = {tuple(c) for c in cells}
    samples = _segment_samples(pts, origin, 0.3)
    assert {tuple(c) for c in np.floor(samples / RES).astype(int)} <= have
    # every cell is crossed by a segment: its centre is within a half-diagonal of one
    centres = cell_centres(cells, RES)
    u = (pts - origin) / np.linalg.norm(pts - origin, axis=1)[:, None]
    w = centres[:, None, :] - pts[None]
    t = np.clip(np.einsum("cnk,nk->cn", w, u), 0.0, 0.3)
    d = np.linalg.norm(w - t[..., None] * u[None], axis=2).min(axis=1)
    assert d.max() <= DIAG / 2 + 1e-12


def test_compiled_shadow_cells_equal_the_numpy_cells(rng, kernels):
    pts = rng.uniform(-0.4, 0.4, (300, 3)) + np.array([1.0, 0.0, 1.0])
    origin = np.array([2.3, -0.4, 1.5])
    start = rng.uniform(0.0, 0.2, 300)
    stop = rng.uniform(0.05, 0.5, 300)
    caps = (np.array([[0.2, 0.0, 1.0]]), np.array([[0.0, 0.3, 0.2]]), np.array([1 / 0.13]),
            np.array([0.1]), 0.5)  # fmt: skip
    # floor_z not on a cell boundary: a shadow ending exactly on one is a tie either way
    kw = dict(centre=(0.0, 0.0, 1.0), radius=1.4, floor_z=0.613, start=start, stop=stop)
    got = []
    for flag in (True, False):
        fast.set_enabled(flag)
        got.append(shadow_cells(pts, origin, 0.35, RES, capsules=caps, **kw))
    a, b = (np.unique(g, axis=0) for g in got)
    np.testing.assert_array_equal(a, b)
    assert len(a) > 300


def test_shadows_stop_at_the_floor_and_the_workspace_ball():
    pts = np.array([[1.0, 0.0, 0.3], [1.2, 0.0, 1.0]])
    origin = np.array([2.0, 0.0, 1.5])  # looking down: the first shadow reaches the floor
    cells = cell_centres(shadow_cells(pts, origin, np.inf, RES, radius=1.3, floor_z=0.2), RES)
    assert cells[:, 2].min() >= 0.2 - RES
    assert np.linalg.norm(cells, axis=1).max() <= 1.3 + DIAG


def test_bad_shadow_arguments_raise():
    with pytest.raises(InvalidParameterError, match="depth"):
        shadow_cells(np.zeros((1, 3)), (1.0, 0, 0), 0.0, RES)
    with pytest.raises(InvalidParameterError, match="finite workspace radius"):
        shadow_cells(np.zeros((1, 3)), (1.0, 0, 0), np.inf, RES)
    with pytest.raises(InvalidParameterError, match="camera centre"):
        shadow_cells(np.ones((1, 3)), (1.0, 1.0, 1.0), 0.3, RES)


def _forearm_camera() -> DepthCamera:
    """A Kinect 1.5 m in front of the DIA10's forearm tip (at q_home), looking along −x."""
    return DepthCamera.kinect_v1(pose=look_at((2.4, 0.66, 1.34), (0.7, 0.66, 1.34)))


def _link_distance(robot, q, obstacles, link="left_link_b_0"):
    st = RobotState(robot, q)
    d = LinkDistanceCalculator(robot, 0.6).compute(st, obstacles)
    k = [li.name for li in d.links].index(link)
    return float(d.distances[k].min()), st


def test_a_sphere_behind_a_wall_is_no_closer_than_the_shadow_that_covers_it(robot):
    """A wall 0.42 m in front of the forearm tip hides a sphere between them: with shadows,
    the tip's distance is the distance to the wall's 0.3 m shadow (brute force over the
    segments, within an octree cell), never more than the true distance to the sphere."""
    q = robot.q_home
    cam = _forearm_camera()
    wall = Box.from_bounds((1.30, 0.46, 1.17), (1.32, 0.86, 1.52), "wall")
    sphere = SceneCapsule.human((1.12, 0.66, 1.34), (1.12, 0.66, 1.34), 0.06, "hidden")
    frame = SyntheticKinect(cam, KinectNoise.off()).render(Scene(robot, [wall, sphere]), 0.0, q)
    assert not (frame.labels == sphere.label).any(), "the sphere must be hidden"
    # the paper's workspace (reach + 5 cm) would crop the wall: use the occlusion one
    ws = Workspace.of_robot(robot, padding=0.6)
    off = Perception(robot, cam, method="exact", workspace=ws).process(frame.depth, 0.0, q)
    on = Perception(robot, cam, method="exact", occlusion=True).process(frame.depth, 0.0, q)
    d_off, st = _link_distance(robot, q, off.obstacles)
    d_on, _ = _link_distance(robot, q, on.obstacles)
    cap = next(c for c in st.capsules() if c.name == "left_link_b_0")
    true = coal.distance(
        coal.Sphere(0.06), pin.SE3(np.eye(3), np.array([1.12, 0.66, 1.34])),
        coal.Capsule(cap.radius, cap.length), _capsule_pose(cap),
        coal.DistanceRequest(), coal.DistanceResult(),
    )  # fmt: skip
    wall_pts = off.points[off.kept]
    samples = _segment_samples(wall_pts[::7], cam.pose.translation, 0.3, step=2e-3)
    brute = _capsule_point_distance(cap, samples).min()
    assert d_off > 0.35  # without shadows the tip sees only the wall
    assert brute - DIAG - 1e-3 <= d_on <= brute + 2e-3
    assert d_on <= true


def _capsule_pose(cap) -> pin.SE3:
    z = (cap.b - cap.a) / np.linalg.norm(cap.b - cap.a)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    return pin.SE3(np.column_stack([x, np.cross(z, x), z]), 0.5 * (cap.a + cap.b))


def _capsule_point_distance(cap, p):
    ab = cap.b - cap.a
    s = np.clip((p - cap.a) @ ab / (ab @ ab), 0.0, 1.0)
    return np.linalg.norm(p - cap.a - s[:, None] * ab, axis=1) - cap.radius


@pytest.mark.parametrize("noise", [False, True])
def test_the_arms_own_shadow_creates_no_obstacle(robot, noise):
    """The arm hides part of a wall 0.3 m behind it: the robot's pixels cast no shadow, so
    the arm's distance to the obstacles is that of the wall, with or without shadows."""
    q = robot.q_home
    cam = _forearm_camera()
    wall = Plane(np.array([1.0, 0.0, 0.0]), -0.35, "wall behind the arm")  # x = 0.35 m
    kin = SyntheticKinect(cam, KinectNoise() if noise else KinectNoise.off(), seed=4)
    frame = kin.render(Scene(robot, [wall]), 0.0, q)
    off = Perception(robot, cam, method="exact").process(frame.depth, 0.0, q)
    on = Perception(robot, cam, method="exact", occlusion=True).process(frame.depth, 0.0, q)
    st = RobotState(robot, q)
    calc = LinkDistanceCalculator(robot, 0.6)
    d_off = calc.compute(st, off.obstacles).link_min_distances()
    d_on = LinkDistanceCalculator(robot, 0.6).compute(st, on.obstacles).link_min_distances()
    assert d_off.min() < 0.6  # the wall is in range
    np.testing.assert_array_less(d_off - DIAG - 1e-9, d_on)
    # and nothing at all when the arm is alone in front of empty space
    empty = kin.render(Scene(robot, []), 0.0, q)
    alone = Perception(robot, cam, method="exact", occlusion=True).process(empty.depth, 0.0, q)
    assert alone.obstacles == [] and len(alone.shadow) == 0


def _box_room(lo, hi):
    """A floating box in a room (floor and two walls, so that every pixel measures)."""
    return [
        Box.from_bounds(lo, hi, "box"),
        Plane(np.array([0.0, 0.0, 1.0]), 0.0, "floor"),
        Plane(np.array([1.0, 0.0, 0.0]), -1.0, "wall x"),
        Plane(np.array([0.0, 1.0, 0.0]), -1.6, "wall y"),
    ]


def test_two_orthogonal_views_of_a_box_fuse_to_the_box(robot):
    """A front view (along −x) and a side view (along −y) of a box: each camera alone blocks
    its shadow behind the box; fused, the obstacle is the box within a cell (and covers it)."""
    lo, hi = np.array([0.95, 0.20, 1.00]), np.array([1.15, 0.40, 1.20])
    front = DepthCamera.kinect_v1(pose=look_at((2.6, 0.30, 1.10), (1.05, 0.30, 1.10)))
    side = DepthCamera.kinect_v1(pose=look_at((1.05, 1.90, 1.10), (1.05, 0.30, 1.10)))
    rig = SyntheticCameras([front, side], KinectNoise.off())
    scene = Scene(None, _box_room(lo, hi))
    frames = [(f.depth, f.stamp) for f in rig.render(scene, 0.0)]
    q = robot.q_home
    kw = dict(method="exact", occlusion=True, eta_lim=1.0, clear_noise_m=0.0, clear_pixel_margin=0)
    fused = Perception(robot, [front, side], **kw).process_views(frames, q)
    alone = Perception(robot, front, **kw).process(*frames[0], q)

    def box_cells(res):  # the occupied cells: kept points and every shadow cell
        pts = np.concatenate([res.points[res.kept], res.shadow])
        near = np.all((pts > lo - 0.3) & (pts < hi + 0.3), axis=1)  # the box, not the room
        return np.unique(np.floor(pts[near] / RES).astype(int), axis=0)

    cells = box_cells(fused)
    c = cell_centres(cells, RES)
    outside = np.maximum(np.maximum(lo - c, c - hi), 0.0)
    assert np.linalg.norm(outside, axis=1).max() <= DIAG / 2 + RES  # within a cell
    axes = [np.arange(a + RES, b - RES / 2, RES) for a, b in zip(lo, hi, strict=True)]
    inner = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    have = {tuple(k) for k in cells}
    assert all(tuple(k) in have for k in np.floor(inner / RES).astype(int))  # covers the box
    grown = np.prod(hi - lo + 2 * RES) / RES**3  # cells of the box grown by one cell
    assert len(cells) <= grown
    assert len(box_cells(alone)) > 1.3 * len(cells)  # one camera's shadow blocks more
    # the default pixel margin (edge bleed of real sensors) only keeps more
    kw["clear_pixel_margin"] = 1
    padded = box_cells(Perception(robot, [front, side], **kw).process_views(frames, q))
    assert have <= {tuple(k) for k in padded} and len(padded) < 1.3 * len(cells)


def test_to_the_workspace_limit_a_second_camera_blocks_less_and_only_clears(robot):
    """With no thickness assumed (shadows to the workspace limit) a second camera only clears
    where the first one can judge: around the box (well inside the front camera's view) every
    cell the fused views block is one the front camera blocks alone (within a cell: the
    clearing test's pixel rectangle is conservative at shadow edges), and fewer of them."""
    lo, hi = np.array([0.95, 0.20, 1.00]), np.array([1.15, 0.40, 1.20])
    front = DepthCamera.kinect_v1(pose=look_at((2.6, 0.30, 1.10), (1.05, 0.30, 1.10)))
    side = DepthCamera.kinect_v1(pose=look_at((1.05, 1.90, 1.10), (1.05, 0.30, 1.10)))
    rig = SyntheticCameras([front, side], KinectNoise.off())
    frames = [(f.depth, f.stamp) for f in rig.render(Scene(None, _box_room(lo, hi)), 0.0)]
    q = robot.q_home

    def occupied(cams, depth):
        per = Perception(robot, cams, method="exact", occlusion=True, eta_lim=1.0,
                         shadow_depth_m=depth)  # fmt: skip
        res = per.process_views(frames[: len(cams)], q)
        pts = np.concatenate([res.points[res.kept], res.shadow])
        pts = pts[np.all((pts > lo - 0.3) & (pts < hi + 0.3), axis=1)]  # the box, not the room
        return np.unique(np.floor(pts / RES).astype(int), axis=0)

    alone, fused = occupied([front], np.inf), occupied([front, side], np.inf)
    have = {tuple(k) for k in alone}
    near = [
        any((int(a + i), int(b + j), int(c + k)) in have
            for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1))
        for a, b, c in fused
    ]  # fmt: skip
    assert all(near)
    assert len(fused) < 0.9 * len(alone)


def test_a_free_view_far_in_time_clears_nothing(robot):
    lo, hi = np.array([0.95, 0.20, 1.00]), np.array([1.15, 0.40, 1.20])
    front = DepthCamera.kinect_v1(pose=look_at((2.6, 0.30, 1.10), (1.05, 0.30, 1.10)))
    side = DepthCamera.kinect_v1(pose=look_at((1.05, 1.90, 1.10), (1.05, 0.30, 1.10)))
    rig = SyntheticCameras([front, side], KinectNoise.off())
    f = rig.render(Scene(None, _box_room(lo, hi)), 0.0)
    q = robot.q_home
    kw = dict(method="exact", occlusion=True, eta_lim=1.0, clear_noise_m=0.0, clear_pixel_margin=0)
    sync = Perception(robot, [front, side], **kw).process_views([(g.depth, 0.0) for g in f], q)
    late = Perception(robot, [front, side], **kw).process_views(
        [(f[0].depth, 0.0), (f[1].depth, 0.5)], q
    )
    assert len(late.shadow) > len(sync.shadow)
    assert late.stamp == 0.0  # the oldest capture


def test_seen_free_compiled_equals_numpy_and_zero_pixels_never_clear(rng, kernels):
    cam = DepthCamera.kinect_v1(pose=look_at((2.5, 0.0, 1.0), (0.0, 0.0, 1.0)))
    depth = np.full(cam.shape, 3.0)
    depth[100:140, 150:170] = 0.0  # no measurement
    centres = rng.uniform([-0.5, -0.8, 0.4], [1.5, 0.8, 1.6], (400, 3))
    got = []
    for flag in (True, False):
        fast.set_enabled(flag)
        got.append(seen_free(centres, 0.03, cam, depth))
    np.testing.assert_array_equal(got[0], got[1])
    assert got[0].any() and not got[0].all()
    # a rough surface: the compiled test rejects at the centre's pixel first, then every
    # pixel of the rectangle; both stages decide some cubes
    rough = rng.uniform(1.2, 3.0, cam.shape)
    rough[rng.random(cam.shape) < 0.02] = 0.0
    cubes = (
        cam.pose.translation
        + rng.uniform(0.9, 2.9, (3000, 1))
        * (cam.rays_base[rng.integers(0, cam.width * cam.height, 3000)])
    )
    both = []
    for flag in (True, False):
        fast.set_enabled(flag)
        both.append(seen_free(cubes, 0.01, cam, rough, 0.02, 0))
    np.testing.assert_array_equal(both[0], both[1])
    u, v, z = cam.image_coordinates(cubes)
    inside = (u >= 0) & (v >= 0) & (u < cam.width) & (v < cam.height)
    at_centre = rough[v[inside].astype(int), u[inside].astype(int)] > z[inside] + 0.02
    assert 0 < both[0].sum() < at_centre.sum() < inside.sum()  # the rectangle decides some
    # a cube at the blank pixels' direction is not free
    ray = cam.pose.rotation @ np.array([(160 - cam.cx) / cam.fx, (120 - cam.cy) / cam.fy, 1.0])
    assert not seen_free(cam.pose.translation + 1.5 * ray, 0.03, cam, depth)[0]


def test_seen_free_asks_the_depth_margin_along_the_ray_and_a_pixel_more_sideways(kernels):
    """A cube 1.5 m in front of a camera: a wall 3 cm behind it clears it with a 2 cm depth
    margin, not with a 4 cm one; a blank pixel just outside the cube's own rectangle keeps
    it with the 1-pixel margin (edges bleed), and not without."""
    cam = DepthCamera.kinect_v1(pose=look_at((2.5, 0.0, 1.0), (0.0, 0.0, 1.0)))
    centre = cam.pose.translation + cam.pose.rotation @ np.array([0.0, 0.0, 1.5])
    for flag in (True, False):
        fast.set_enabled(flag)
        wall = np.full(cam.shape, 1.5 + 0.01 + 0.03)  # 3 cm behind the cube's back face
        assert seen_free(centre[None], 0.01, cam, wall, 0.02)[0]
        assert not seen_free(centre[None], 0.01, cam, wall, 0.04)[0]
        # the cube's pixel rectangle, then a blank pixel right beside it
        u = cam.fx * 0.01 / 1.49 + cam.cx
        blank = wall.copy()
        blank[round(cam.cy), int(np.ceil(u)) + 1] = 0.0
        assert not seen_free(centre[None], 0.01, cam, blank, 0.0)[0]
        assert seen_free(centre[None], 0.01, cam, blank, 0.0, pixel_margin=0)[0]
    with pytest.raises(InvalidParameterError, match="pixel_margin"):
        seen_free(centre[None], 0.01, cam, wall, 0.0, pixel_margin=-1)


def test_occlusion_is_off_by_default_and_the_paper_obstacles_are_the_kept_points(robot):
    """The paper profile: no shadow, obstacles made of exactly the kept points."""
    cam = camera_presets("front")[0]
    from hrica.scene import WalkToward

    w = WalkToward()
    f = SyntheticKinect(cam, KinectNoise(), seed=2).render(Scene.paper(robot, [w]),
                                                          w.keyframes[1].t)  # fmt: skip
    per = Perception(robot, cam)
    assert per.occlusion is False and per.cameras == (cam,)
    out = per.process(f.depth, f.stamp, f.q)
    assert len(out.shadow) == 0 and "shadow" not in out.timings_ms
    assert sum(len(o.points) for o in out.obstacles) == int((out.fate == KEPT).sum())
    on = Perception(robot, cam, occlusion=True).process(f.depth, f.stamp, f.q)
    assert sum(len(o.points) for o in on.obstacles) > sum(len(o.points) for o in out.obstacles)


def test_several_cameras_need_one_frame_each(robot):
    cams = camera_presets("front,side")
    per = Perception(robot, cams)
    with pytest.raises(InvalidParameterError, match="process_views"):
        per.process(np.zeros(cams[0].shape), 0.0, robot.q_home)
    with pytest.raises(InvalidParameterError, match="one"):
        per.process_views([(np.zeros(cams[0].shape), 0.0)], robot.q_home)
    with pytest.raises(InvalidParameterError, match="shadow_depth_m"):
        Perception(robot, cams, shadow_depth_m=-1.0)
    with pytest.raises(InvalidParameterError, match="unknown camera preset"):
        camera_presets("front,back")


def test_perceived_distance_error_counts_only_cycles_within_eta_lim():
    from hrica.perception import perceived_distance_error

    true = np.array([0.05, 0.10, 0.30, 0.70, 0.55])
    seen = np.array([0.04, 0.19, np.inf, 0.10, 0.60])  # inf: nothing in range (η_lim)
    e = perceived_distance_error(seen, true, eta_lim=0.6, cell=0.02)
    # counted: 0.05 → −0.01, 0.10 → +0.09, 0.30 → +0.30 (capped at η_lim), 0.55 → +0.05
    assert e["perceived_distance_cycles"] == 4
    assert e["perceived_distance_error_max_m"] == pytest.approx(0.30)
    assert e["perceived_distance_optimistic_fraction"] == pytest.approx(0.75)
    assert e["perceived_distance_error_p99_m"] == pytest.approx(
        np.percentile([-0.01, 0.09, 0.3, 0.05], 99)
    )
    assert np.isnan(perceived_distance_error([0.1], [0.9])["perceived_distance_error_max_m"])


def test_experiments_take_cameras_and_occlusion_and_report_the_error(robot):
    from hrica.experiments.run import (
        ExperimentConfig,
        experiment_scenario,
        experiment_sensing,
        validate_config,
    )

    with pytest.raises(InvalidParameterError, match="unknown camera preset"):
        validate_config(ExperimentConfig(cameras="front,back"))
    paper = experiment_scenario(ExperimentConfig(), robot)
    two = experiment_scenario(ExperimentConfig(cameras="front,side"), robot)
    assert len(paper.cameras) == 1 and len(two.cameras) == 2
    assert two.cameras[0] == paper.cameras[0]  # "front" is the experiment's own Kinect
    sensing = experiment_sensing(ExperimentConfig(occlusion=True, cameras="front,side"), two)
    assert sensing.perception.occlusion and len(sensing.perception.cameras) == 2
    sensing.history.append(3.0, robot.q_home)
    frame = sensing.capture(3.0, robot.q_home)
    assert frame.n_pixels == 2 * 320 * 240 and frame.result.view.max() == 1


@pytest.mark.parametrize("depth", [np.inf, 0.3])
def test_no_fused_shadow_cell_is_one_the_first_camera_saw_free(robot, depth):
    """The invariant of the fusion rule, frame by frame, in the walk-across (also at the
    edge of the front camera's view): no shadow cell of the fused views lies where the front
    camera saw free space (the clearing test at the pair's margins), nor does any shadow
    cell of the front camera alone. So where the front camera judges (a cell it blocks, or
    one it saw free) the fused views block only cells it blocks, and measured points."""
    from hrica.bench.occlusion import WALK_ACROSS
    from hrica.scenarios.paper import experiment_start
    from hrica.scene import KeyframedWalk

    walk = KeyframedWalk(WALK_ACROSS)
    scene = Scene.paper(robot, [walk])
    q = experiment_start(1, robot)
    rig = SyntheticCameras(camera_presets("front,side"), KinectNoise.off())
    kw = dict(method="exact", occlusion=True, shadow_depth_m=depth)
    fused = Perception(robot, rig.cameras, **kw)
    alone = Perception(robot, rig.cameras[:1], **kw)
    front = rig.cameras[0]
    assert front == camera_presets("front")[0]
    n_shadow = n_cleared = 0
    for t in (1.6, 2.4, 3.3, 4.2):  # the person entering the front view, then in front
        frames = rig.render(scene, t, q)
        z_front = front.depth_in_metres(frames[0].depth)
        rho = fused.clear_speed * abs(frames[1].stamp - frames[0].stamp)
        for per, fr in ((fused, frames), (alone, frames[:1])):
            res = per.process_views([(f.depth, f.stamp) for f in fr], q)
            free = seen_free(res.shadow, 0.5 * RES + rho, front, z_front,
                             per.clear_noise_m, per.clear_pixel_margin)  # fmt: skip
            assert not free.any(), (t, len(fr), int(free.sum()))
            n_shadow += len(res.shadow)
        # the test can fail: the side camera alone blocks cells the front camera saw free
        side = Perception(robot, rig.cameras[1:], **kw).process_views(
            [(frames[1].depth, frames[1].stamp)], q
        )
        n_cleared += int(
            seen_free(
                side.shadow,
                0.5 * RES + rho,
                front,
                z_front,
                alone.clear_noise_m,
                alone.clear_pixel_margin,
            ).sum()
        )
    assert n_shadow > 1000 and n_cleared > 100


def test_the_bench_cell_keys_round_trip(rng):
    from hrica.bench.occlusion import _cells, _keys

    cells = rng.integers(-(1 << 19), 1 << 19, (500, 3))
    np.testing.assert_array_equal(_cells(_keys(cells)), cells)


def test_a_caster_beyond_the_influence_ball_still_shades_the_arm(robot):
    """A wall farther than reach + η_lim from the robot is within the casters' limit: its
    shadow (here 0.6 m deep) reaches ≈ 0.3 m of the arm, so it must not be cropped before it
    can cast (the workspace is padded by the casters' limit, not by η_lim)."""
    q = robot.q_home
    cam = DepthCamera.kinect_v1(pose=look_at((3.0, 0.66, 1.34), (0.7, 0.66, 1.34)))
    wall = Box.from_bounds((1.78, 0.56, 1.24), (1.80, 0.76, 1.44), "wall")
    frame = SyntheticKinect(cam, KinectNoise.off()).render(Scene(robot, [wall]), 0.0, q)
    perception = Perception(robot, cam, method="exact", occlusion=True, shadow_depth_m=0.6)
    on = perception.process(frame.depth, 0.0, q)
    wall_pts = on.points[frame.labels.ravel()[on.pixels] == wall.label]
    assert len(wall_pts) > 100
    assert not Workspace.of_robot(robot, padding=perception.eta_lim).contains(wall_pts).any()
    assert on.obstacles, "the wall was cropped before its shadow was cast"
    st = RobotState(robot, q)
    d = LinkDistanceCalculator(robot, perception.eta_lim).compute(st, on.obstacles)
    samples = _segment_samples(wall_pts[::5], cam.pose.translation, 0.6, step=2e-3)
    brute = min(_capsule_point_distance(c, samples).min() for c in st.capsules())
    assert brute < perception.eta_lim - 0.2
    assert brute - DIAG - 1e-3 <= float(d.distances.min()) <= brute + 2e-3
