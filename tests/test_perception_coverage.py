"""What no camera sees (issue #13): the unseen cells, the coverage and ``unseen="occupied"``.

Proves: the cells cover every unseen point of the ball (checked on points drawn at random and
tested with an independent pin-hole projection); the unseen fraction of the influence region
agrees with brute-force sampling; a link's distance to the unseen cells is at most the
distance to any unseen sample point and at least it minus a cell diagonal; with
``unseen="occupied"`` a sphere outside every view near a link is perceived no farther than it
is (with ``"free"`` it is not perceived at all); the profiles' default is decided in one place
and the paper's profile keeps ``"free"``.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest

from hrica.avoidance.link_distances import LinkDistanceCalculator
from hrica.exceptions import InvalidParameterError
from hrica.obstacles import Obstacle
from hrica.perception import (
    DepthCamera,
    Perception,
    UnseenSpace,
    UnseenSpaceWarning,
    look_at,
    seen_by,
)
from hrica.runner import resolve_unseen
from hrica.runner.profiles import UNSEEN_BY_DEFAULT
from hrica.state import RobotState

ETA = 0.6


@pytest.fixture(scope="module")
def camera() -> DepthCamera:
    """A Kinect in front of the DIA10 aimed at its left arm: the right arm is out of view."""
    return DepthCamera.kinect_v1(pose=look_at((2.25, 0.0, 0.96), (0.5, 0.6, 1.1)))


@pytest.fixture(scope="module")
def space(robot, camera) -> UnseenSpace:
    return UnseenSpace(robot, [camera], ETA, resolution=0.05)


def _seen_brute(camera: DepthCamera, p: np.ndarray) -> np.ndarray:
    """Pin-hole test written out again: p_d = R_rdᵀ (p − p_rd), pixel within the image."""
    R, t = camera.pose.rotation, camera.pose.translation
    out = np.zeros(len(p), dtype=bool)
    for k, x in enumerate(p):
        x_d, y_d, z_d = R.T @ (x - t)
        if not camera.near <= z_d <= camera.far:
            continue
        u = camera.fx * x_d / z_d + camera.cx
        v = camera.fy * y_d / z_d + camera.cy
        out[k] = -0.5 <= u <= camera.width - 0.5 and -0.5 <= v <= camera.height - 0.5
    return out


def _clearance(robot, q, p: np.ndarray) -> np.ndarray:
    """Distance of points (N, 3) to the nearest moving capsule at q, by brute force."""
    st = RobotState(robot)
    st.update(q)
    c = np.full(len(p), np.inf)
    for cap in st.capsules():
        if cap.joint == 0:
            continue
        ab = cap.b - cap.a
        t = np.clip((p - cap.a) @ ab / (ab @ ab), 0.0, 1.0)
        c = np.minimum(c, np.linalg.norm(p - cap.a - t[:, None] * ab, axis=1) - cap.radius)
    return c


def _influence_samples(robot, q, n, rng):
    """Uniform random points of the influence region {0 < c ≤ η_lim} (rejection)."""
    st = RobotState(robot)
    st.update(q)
    caps = [c for c in st.capsules() if c.joint > 0]
    ends = np.array([e for c in caps for e in (c.a, c.b)])
    lo, hi = ends.min(axis=0) - 0.8, ends.max(axis=0) + 0.8
    out = []
    while sum(len(o) for o in out) < n:
        p = rng.uniform(lo, hi, size=(20_000, 3))
        c = _clearance(robot, q, p)
        out.append(p[(c > 0) & (c <= ETA) & (p[:, 2] >= 0.05)])  # above the floor cut
    return np.concatenate(out)[:n]


def test_seen_by_is_the_pinhole_projection_within_the_image_and_the_depth_range(camera, rng):
    p = rng.uniform((-1.0, -2.0, -0.5), (5.0, 2.0, 2.5), size=(3000, 3))
    assert np.array_equal(seen_by([camera], p), _seen_brute(camera, p))


def test_the_unseen_cells_cover_every_unseen_point_of_the_ball(space, camera, rng):
    ws = space.workspace
    d = rng.normal(size=(40_000, 3))
    p = ws.centre + d / np.linalg.norm(d, axis=1)[:, None] * ws.radius * rng.uniform(
        0, 1, size=(len(d), 1)
    ) ** (1 / 3)
    p = p[p[:, 2] >= ws.floor_z][:5000]
    unseen = p[~_seen_brute(camera, p)]
    assert len(unseen) > 500  # the test has something to check
    keys = {tuple(k) for k in np.floor(space.cells / space.resolution).astype(np.int64)}
    missing = [x for x in np.floor(unseen / space.resolution).astype(np.int64)
               if tuple(x) not in keys]  # fmt: skip
    assert not missing


def test_the_unseen_fraction_agrees_with_brute_force_sampling(robot, space, camera, rng):
    q = np.zeros(robot.nq)
    cov = space.coverage(q)
    p = _influence_samples(robot, q, 6000, rng)
    brute = float(np.mean(~_seen_brute(camera, p)))
    assert 0.05 < brute < 0.95  # a partial view: both sides are tested
    assert abs(cov.unseen_fraction - brute) < 0.03  # 6000 samples: σ ≈ 0.006, grid 5 cm


def test_a_link_distance_to_the_unseen_cells_brackets_the_nearest_unseen_sample(
    robot, space, camera, rng
):
    q = np.zeros(robot.nq)
    dist, names = space.link_distances(q)
    st = RobotState(robot)
    st.update(q)
    caps = {c.name: c for c in st.capsules()}
    ws = space.workspace
    p = rng.uniform(ws.centre - ws.radius, ws.centre + ws.radius, size=(200_000, 3))
    p = p[~seen_by([camera], p) & ws.contains(p)]
    for d, name in zip(dist, names, strict=True):
        c = caps[name]
        ab = c.b - c.a
        t = np.clip((p - c.a) @ ab / (ab @ ab), 0.0, 1.0)
        brute = max(
            0.0, float(np.min(np.linalg.norm(p - c.a - t[:, None] * ab, axis=1))) - c.radius
        )
        assert d <= brute + 1e-9, name  # the cells cover U: never farther than an unseen point
        assert d >= brute - space.resolution * math.sqrt(3) - 0.03, name  # 200k samples: 3 cm


@pytest.mark.filterwarnings("ignore::hrica.perception.plausibility.DepthPlausibilityWarning")
@pytest.mark.parametrize("two", [False, True], ids=["one camera (boxes)", "two (cells)"])
def test_a_sphere_outside_every_view_near_a_link_is_perceived_no_farther_than_it_is(
    robot, camera, rng, two
):
    from hrica.scene.cameras import camera_preset

    q = np.zeros(robot.nq)
    cams = [camera, camera_preset("side")] if two else [camera]
    occupied = Perception(robot, cams, unseen="occupied")
    free = Perception(robot, cams)
    wall = [(np.zeros(c.shape), 0.0) for c in cams]  # nothing measured; the sphere is unseen
    calc = LinkDistanceCalculator(robot, ETA)
    st = RobotState(robot)
    st.update(q)
    r_s = 0.08
    tried = 0
    for c in rng.uniform((-0.6, -1.2, 0.3), (1.2, 1.2, 1.8), size=(20_000, 3)):
        ball = c + r_s * np.vstack([np.eye(3), -np.eye(3), np.zeros((1, 3))])
        if seen_by(cams, ball).any():
            continue
        true = float(_clearance(robot, q, c[None])[0]) - r_s
        if not 0.02 < true < 0.5:
            continue
        tried += 1
        got = calc.compute(st, occupied.process_views(wall, q).obstacles).min_distance
        assert got <= true + 1e-9, (c, got, true)
        assert calc.compute(st, free.process_views(wall, q).obstacles).min_distance == ETA
        if tried == 5:
            break
    assert tried == 5


def test_the_start_up_check_warns_when_part_of_d_i_is_unseen(robot, space):
    with pytest.warns(UnseenSpaceWarning, match="seen by no camera"):
        cov = space.warn_if_unseen(np.zeros(robot.nq))
    assert cov.unseen_fraction_within_d_i > 0.0
    assert cov.min_distance == 0.0  # the right arm is out of this camera's view


def test_a_camera_that_sees_the_whole_influence_region_leaves_no_cell_near_the_arm(robot):
    wide = DepthCamera(320, 240, 40.0, 40.0, 159.5, 119.5, look_at((0.3, 0.0, 6.0), (0.3, 0.0, 0.0),
                       (1.0, 0.0, 0.0)), near=0.5, far=12.0)  # fmt: skip
    space = UnseenSpace(robot, [wide], ETA, resolution=0.08)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UnseenSpaceWarning)
        cov = space.warn_if_unseen(np.zeros(robot.nq))
    assert cov.unseen_fraction == 0.0
    assert not len(space.cells)
    assert Perception(robot, wide, unseen="occupied").unseen_space.obstacles() == []


def test_the_unseen_option_is_checked_and_defaults_to_free_for_every_profile(robot):
    with pytest.raises(InvalidParameterError, match="unseen must be one of"):
        Perception(robot, DepthCamera.kinect_v1(), unseen="maybe")
    assert set(UNSEEN_BY_DEFAULT) == {"off", "ssm", "evade"}
    for profile in ("off", "ssm", "evade", "watchdog"):
        assert resolve_unseen(profile) == "free"
        assert resolve_unseen(profile, "occupied") == "occupied"
    with pytest.raises(InvalidParameterError, match="'free' or 'occupied'"):
        resolve_unseen("evade", "on")


def test_a_run_reports_its_coverage_and_the_config_passes_the_option_to_the_perception(
    robot, space
):
    from types import SimpleNamespace

    from hrica.experiments.run import ExperimentConfig, experiment_scenario, experiment_sensing
    from hrica.perception import UnseenCoverage
    from hrica.safety.soak import SoakConfig

    q0, q1 = np.full(robot.nq, 0.3), np.zeros(robot.nq)
    with pytest.warns(UnseenSpaceWarning):
        run = UnseenCoverage(SimpleNamespace(unseen_space=space), q0)
    run.record(q1)
    m = run.metrics()
    assert m["unseen_influence_fraction"] == space.coverage(q0).unseen_fraction
    assert m["unseen_min_distance_m"] == min(space.coverage(q).min_distance for q in (q0, q1))
    for unseen in ("free", "occupied"):
        cfg = ExperimentConfig(number=1, safety="evade", unseen=unseen, duration_s=0.1)
        assert experiment_sensing(cfg, experiment_scenario(cfg, robot)).perception.unseen == unseen
        assert SoakConfig(safety="evade", unseen=unseen).unseen == unseen
    with pytest.raises(InvalidParameterError):
        SoakConfig(safety="evade", unseen="on")


@pytest.mark.parametrize(
    ("argv", "expected"), [([], "free"), (["--unseen", "occupied"], "occupied")]
)
def test_hrica_experiment_takes_unseen_and_its_json_names_it_when_not_free(argv, expected):
    from hrica.cli import _config, build_parser
    from hrica.experiments.run import ExperimentResult

    args = build_parser().parse_args(["experiment", "3", "--safety", "evade", *argv])
    config = _config(args, 3)
    assert config.resolved_unseen() == expected
    doc = ExperimentResult(config, {}, None).to_json_dict()
    assert doc.get("unseen", "free") == expected


def _faces(cam: DepthCamera) -> list[tuple[np.ndarray, float]]:
    """V's faces as (n, b), V = {n · p ≤ b}, base frame: planes through the camera centre and
    the rays of two image corners, and the depth planes near and far (derived anew)."""
    R, t = cam.pose.rotation, cam.pose.translation
    corners = [(-0.5, -0.5), (cam.width - 0.5, -0.5), (cam.width - 0.5, cam.height - 0.5),
               (-0.5, cam.height - 0.5)]  # fmt: skip
    rays = [R @ np.array([(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0]) for u, v in corners]
    axis = R[:, 2]
    out = [(-axis, -cam.near - axis @ t), (axis, cam.far + axis @ t)]
    for r1, r2 in zip(rays, rays[1:] + rays[:1], strict=True):
        n = np.cross(r1, r2)
        n /= np.linalg.norm(n) * (1.0 if n @ axis < 0 else -1.0)  # outward: away from the axis
        out.append((n, float(n @ t)))
    return out


def test_one_cameras_half_space_boxes_are_exact_where_the_cells_are_conservative(robot, space):
    q = np.zeros(robot.nq)
    st = RobotState(robot)
    st.update(q)
    calc = LinkDistanceCalculator(robot, 2.0)  # a cutoff beyond every link's distance to U
    boxes = calc.compute(st, space.half_spaces()).link_min_distances()
    grid = Obstacle.from_points(space.obstacle_cells, space.resolution)
    cells = calc.compute(st, [grid]).link_min_distances()
    cam = space.cameras[0]
    caps = [c for c in st.capsules() if c.joint > 0]
    inside = 0
    for i, c in enumerate(caps):
        ends = np.array([c.a, c.b])
        if not seen_by([cam], ends).all():
            assert boxes[i] <= 0.0 and cells[i] <= 0.0, c.name  # in U: contact
            continue
        inside += 1  # V is convex: the whole axis is in it; its distance to U is exact
        exact = min(b - float((ends @ n).max()) for n, b in _faces(cam)) - c.radius
        assert boxes[i] == pytest.approx(exact, abs=1e-6), c.name
        assert cells[i] <= exact + 1e-9, c.name  # the cells: conservative by a diagonal
        assert cells[i] >= exact - space.resolution * math.sqrt(3) - 1e-9, c.name
    assert inside >= 3 and inside < len(caps)  # both cases are checked
