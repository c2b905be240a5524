"""The occlusion obstacles against brute force: interior cells left out of the octrees change
no distance, and the bounded ray walk drops no shadow cell that can matter (issue 13)."""

from __future__ import annotations

import coal
import numpy as np
import pytest

from hrica import fast
from hrica.avoidance.link_distances import LinkDistanceCalculator
from hrica.exceptions import InvalidParameterError
from hrica.obstacles import Obstacle
from hrica.perception import DepthCamera, Perception, boundary_cells, cell_centres, look_at
from hrica.perception.fate import PointFate
from hrica.perception.shadow import _shadow_cells_numpy, shadow_cells, shadow_lengths
from hrica.scene import KinectNoise, Scene, SceneCapsule, SyntheticKinect
from hrica.state import RobotState

RES = 0.02


@pytest.fixture()
def kernels():
    """Restore the compiled-paths switch after a test that flips it."""
    before = fast.enabled()
    yield
    fast.set_enabled(before)


def _box_distance(x: np.ndarray, cells: np.ndarray) -> np.ndarray:
    """min over the cubes [k res, (k + 1) res]³ of the distance to each point x (N, 3)."""
    lo, hi = cells * RES, (cells + 1) * RES
    gap = np.maximum(np.maximum(lo[None] - x[:, None], x[:, None] - hi[None]), 0.0)
    return np.sqrt((gap * gap).sum(axis=2)).min(axis=1)


def _blob(rng) -> np.ndarray:
    """Distinct cells of a random blob: a ball with holes and loose cells (has an interior)."""
    k = np.stack(np.meshgrid(*[np.arange(14)] * 3, indexing="ij"), -1).reshape(-1, 3)
    r = np.linalg.norm(k - rng.uniform(5, 9, 3), axis=1)
    keep = (r < rng.uniform(4, 6)) & (rng.random(len(k)) > 0.05)
    keep |= rng.random(len(k)) < 0.03
    return k[keep]


@pytest.mark.parametrize("seed", range(4))
def test_boundary_cells_leave_every_distance_from_outside_unchanged(seed, kernels):
    rng = np.random.default_rng(seed)
    cells = _blob(rng)
    split = rng.random(len(cells)) < 0.3  # "measured" cells and queried "shadow" cells
    occupied, query = cells[split], cells[~split]
    masks = []
    for on in (True, False):
        fast.set_enabled(on)
        masks.append(boundary_cells(occupied, query))
    np.testing.assert_array_equal(masks[0], masks[1])
    mask = masks[0]
    assert 0 < mask.sum() < len(query)  # there is an interior, and it is dropped
    have = {tuple(c) for c in cells}
    for c, m in zip(query, mask, strict=True):  # interior ⟺ all 26 neighbours occupied
        full = all(
            tuple(c + np.array([i, j, k])) in have
            for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
        )  # fmt: skip
        assert m == (not full)
    x = rng.uniform(-0.05, 0.33, (3000, 3))
    outside = _box_distance(x, cells) > 0.0
    full_d = _box_distance(x[outside], cells)
    hollow_d = _box_distance(x[outside], np.concatenate([occupied, query[mask]]))
    np.testing.assert_allclose(hollow_d, full_d, rtol=0, atol=1e-12)


def _person_scene(robot, rng):
    """One to three upright capsules (people, arms) at random in front of the arm."""
    parts = []
    for i in range(int(rng.integers(1, 4))):
        x, y = rng.uniform(0.95, 1.35), rng.uniform(0.2, 1.1)
        z0 = rng.uniform(0.7, 1.1)
        r = rng.uniform(0.05, 0.16)
        parts.append(SceneCapsule.human((x, y, z0), (x, y, z0 + rng.uniform(0.1, 0.6)), r, f"p{i}"))
    return Scene(robot, parts)


@pytest.mark.parametrize("seed", range(3))
def test_occlusion_obstacles_equal_the_unbounded_ray_walk_of_every_point(robot, seed):
    """Random scenes: the pipeline's occupied cells (kept points and every shadow cell) hold
    every cell of the full per-pixel ray walk (no start offset, no end bound) of every
    non-robot point that matters — cropped to the region the cells are kept in (centre within
    η_lim + a half-diagonal, outside the padded body) — and nothing else, and the link
    distances to its hollow octrees equal those to an octree of all those cells."""
    rng = np.random.default_rng(100 + seed)
    q = robot.q_home + rng.uniform(-0.3, 0.3, robot.nq)
    eye = (2.4, rng.uniform(0.2, 1.1), rng.uniform(0.9, 1.6))
    cam = DepthCamera.kinect_v1(pose=look_at(eye, (0.8, 0.6, 1.1)))
    frame = SyntheticKinect(cam, KinectNoise.off()).render(_person_scene(robot, rng), 0.0, q)
    per = Perception(robot, cam, method="exact", occlusion=True, min_cluster_points=1)
    res = per.process(frame.depth, 0.0, q)
    ws = per.workspace
    casters = res.points[(res.fate == PointFate.KEPT) | (res.fate == PointFate.OUTSIDE_INFLUENCE)]
    origin = cam.pose.translation
    u = casters - origin
    u /= np.linalg.norm(u, axis=1)[:, None]
    length = shadow_lengths(casters, u, per.shadow_depth_m, ws.centre, ws.radius, ws.floor_z)
    go = length > 0
    brute = _shadow_cells_numpy(casters[go], u[go], length[go], RES)
    keep = per.body.classify(cell_centres(brute, RES), q, per.eta_lim + per.half_diagonal)[1]
    brute = brute[keep]
    got = np.floor(res.shadow / RES).astype(np.int64)
    kept_cells = np.floor(res.points[res.kept] / RES).astype(np.int64)
    want_set = {tuple(c) for c in brute}
    got_set = {tuple(c) for c in got}
    assert len(want_set) > 100  # the scene casts shadows into the range of influence
    assert want_set == got_set
    # distances: the hollow octrees against an octree of every occupied cell
    state = RobotState(robot, q)
    full = Obstacle.from_points(
        cell_centres(np.unique(np.concatenate([kept_cells, brute]), axis=0), RES), RES
    )
    d_got = LinkDistanceCalculator(robot, 0.6).compute(state, res.obstacles)
    d_full = LinkDistanceCalculator(robot, 0.6).compute(state, [full])
    assert sum(len(o.points) for o in res.obstacles) < len(got_set) + (res.kept.sum())
    np.testing.assert_allclose(
        d_got.link_min_distances(), d_full.link_min_distances(), rtol=0, atol=1e-9
    )


@pytest.mark.parametrize("kernels_on", [True, False])
def test_a_cell_repeated_in_the_query_is_marked_once_at_its_first_row(rng, kernels, kernels_on):
    """Two cameras' shadows of one cluster repeat cells: the boundary mask marks each
    distinct cell once, at its first row, and equals the mask of the distinct cells."""
    fast.set_enabled(kernels_on)
    cells = _blob(rng)
    occupied, query = cells[::5], np.delete(cells, np.s_[::5], axis=0)
    twice = np.concatenate([query, query[::-1][: len(query) // 2]])
    once = boundary_cells(occupied, query)
    mask = boundary_cells(occupied, twice)
    np.testing.assert_array_equal(mask[: len(query)], once)
    assert not mask[len(query) :].any()
    assert 0 < once.sum() < len(query)  # the blob has an interior


def _walk_cases(rng, n=200):
    """Rays along the axes and the diagonals (ties between axes: the ray passes exactly
    through cell edges), starting near a cell face, then random rays."""
    ties = [(1, 0, 0), (0, -1, 0), (0, 0, 1), (1, 1, 0), (-1, 1, 1), (1, -1, -1), (0, 1, -1)]
    dirs = np.concatenate([np.array(ties, dtype=float), rng.normal(size=(n, 3))])
    dirs /= np.linalg.norm(dirs, axis=1)[:, None]
    pts = rng.uniform(0.9, 1.1, (len(dirs), 3))
    pts[: len(ties)] = np.round(pts[: len(ties)] / RES) * RES + 0.003
    return pts, dirs, len(ties)


def _closure_distance(x, cells):
    """Distance of the points x (N, 3) to the union of the closed cells."""
    return _box_distance(x, cells)


def test_the_slab_walk_visits_the_cells_of_the_exact_segment_reference(rng, kernels):
    """The compiled slab-by-slab walk against the numpy reference (the cells of the
    midpoints between consecutive boundary crossings), ray by ray: equal for rays in general
    position. For rays through cell edges and corners (axis ties) the cells that only touch
    the ray there are a tie either way, so there both must hold every point of the segment
    in their closure, and every cell must touch it."""
    pts, dirs, n_ties = _walk_cases(rng)
    origins = pts - 2.0 * dirs  # one camera per ray: the shadow goes along dirs
    for i in range(len(pts)):
        depth = float(rng.uniform(0.01, 0.4))
        got = []
        for flag in (True, False):
            fast.set_enabled(flag)
            got.append(shadow_cells(pts[i : i + 1], origins[i], depth, RES))
        if i >= n_ties:
            assert {tuple(c) for c in got[0]} == {tuple(c) for c in got[1]}, i
            continue
        t = np.linspace(0.0, depth, 2001)
        seg = pts[i] + t[:, None] * dirs[i]
        for cells in got:
            assert _closure_distance(seg, cells).max() <= 1e-12
            # each closed cell meets the segment (to the samples' spacing)
            touch = [_closure_distance(seg, c[None]).min() for c in cells]
            assert max(touch) <= depth / 2000 + 1e-12


def test_labelled_shadow_cells_are_the_cells_of_each_group_on_its_own(rng, kernels):
    """With labels (the clusters of one camera in one walk) each group's cells are exactly
    the cells of its points alone, compiled and numpy alike."""
    pts = rng.uniform(-0.3, 0.3, (240, 3)) + np.array([1.0, 0.2, 1.0])
    labels = np.repeat(np.arange(4), 60)
    origin = np.array([2.5, 0.1, 1.2])
    for flag in (True, False):
        fast.set_enabled(flag)
        cells, groups = shadow_cells(pts, origin, 0.3, RES, labels=labels)
        assert (np.diff(groups) >= 0).all()
        for g in range(4):
            alone = shadow_cells(pts[labels == g], origin, 0.3, RES)
            mine = cells[groups == g]
            assert len(mine) == len({tuple(c) for c in mine})  # distinct per group
            assert {tuple(c) for c in mine} == {tuple(c) for c in alone}
    with pytest.raises(InvalidParameterError, match="non-decreasing"):
        shadow_cells(pts, origin, 0.3, RES, labels=labels[::-1])


def test_the_boundary_pass_gives_the_octree_cells_of_the_cloud_it_keeps(rng, kernels):
    """The compiled boundary pass also returns the distinct cells of the measured cells and
    the boundary shadow cells, in octree_of's order: the octree built from them is the one
    octree_of builds from the obstacle's cloud (kept points + boundary cell centres)."""
    from hrica.perception.pipeline import octree_of
    from hrica.perception.shadow import _boundary_and_first

    fast.set_enabled(True)
    cells = _blob(rng)
    pts = (cells[::4] + rng.uniform(0.0, 1.0, (len(cells[::4]), 3))) * RES  # "measured"
    query = np.concatenate([cells, cells[::7]])  # repeated rows, as with two cameras
    outer, first, occ = _boundary_and_first(np.floor(pts * (1.0 / RES)), query)
    assert occ is not None and 0 < outer.sum() < first.sum()
    cloud = np.concatenate([pts, cell_centres(query[outer], RES)])
    want = np.unique(np.floor(cloud / RES).astype(np.int64), axis=0)  # lexicographic
    np.testing.assert_array_equal(occ, want)
    a = coal.makeOctree(cell_centres(occ, RES), RES).toBoxes()
    np.testing.assert_array_equal(np.asarray(a), np.asarray(octree_of(cloud, RES).toBoxes()))


@pytest.mark.parametrize("seed", range(2))
def test_every_occlusion_obstacle_is_the_octree_of_its_points(robot, seed, kernels):
    """Compiled or not, each obstacle's octree equals octree_of of its own points, and both
    paths give the same clouds up to the order of the shadow cells (scenes in general
    position: no ray through a cell edge)."""
    from hrica.perception.pipeline import octree_of

    rng = np.random.default_rng(200 + seed)
    q = robot.q_home + rng.uniform(-0.3, 0.3, robot.nq)
    cam = DepthCamera.kinect_v1(pose=look_at((2.4, 0.5, 1.3), (0.8, 0.6, 1.1)))
    frame = SyntheticKinect(cam, KinectNoise.off()).render(_person_scene(robot, rng), 0.0, q)
    clouds = []
    for flag in (True, False):
        fast.set_enabled(flag)
        res = Perception(robot, cam, method="exact", occlusion=True).process(frame.depth, 0.0, q)
        assert res.obstacles and len(res.shadow)
        for o in res.obstacles:
            want = octree_of(o.points, RES).toBoxes()
            np.testing.assert_array_equal(np.asarray(o.geometry.toBoxes()), np.asarray(want))
        clouds.append([o.points for o in res.obstacles])
    for a, b in zip(*clouds, strict=True):
        np.testing.assert_array_equal(np.unique(a, axis=0), np.unique(b, axis=0))


@pytest.mark.parametrize("method", ["spheres", "capsules", "exact"])
def test_the_one_pass_filter_and_cropped_walk_give_the_definitions_fates_and_cells(
    robot, method, kernels
):
    """Compiled, the self-filter with occlusion is one clearance pass (capsule units) and the
    shadow walk crops its cells in the same call; numpy, the body filter's classify and
    shadow_cells + classify of the cell centres. Same fates, clusters, shadow cells and
    obstacle points (up to the order of the cells), for every filter method (sphere units
    take the classify path)."""
    rng = np.random.default_rng(7)
    q = robot.q_home + rng.uniform(-0.3, 0.3, robot.nq)
    cam = DepthCamera.kinect_v1(pose=look_at((2.4, 0.5, 1.3), (0.8, 0.6, 1.1)))
    people = [
        SceneCapsule.human((1.1, 0.5, 0.8), (1.1, 0.5, 1.4), 0.12, "near"),
        SceneCapsule.human((1.5, 1.0, 0.8), (1.5, 1.0, 1.5), 0.15, "beyond eta: casts"),
        SceneCapsule.human((0.4, 0.2, 0.9), (1.7, 1.2, 1.3), 0.06, "across eta and the cap"),
    ]
    frame = SyntheticKinect(cam, KinectNoise.off()).render(Scene(robot, people), 0.0, q)
    out = []
    for flag in (True, False):
        fast.set_enabled(flag)
        per = Perception(robot, cam, method=method, occlusion=True, min_cluster_points=1)
        out.append(per.process(frame.depth, 0.0, q))
    on, off = out
    assert len(on.shadow) > 100 and (on.fate == PointFate.OUTSIDE_INFLUENCE).any()
    np.testing.assert_array_equal(on.fate, off.fate)
    np.testing.assert_array_equal(on.cluster, off.cluster)
    np.testing.assert_array_equal(np.unique(on.shadow, axis=0), np.unique(off.shadow, axis=0))
    for a, b in zip(on.obstacles, off.obstacles, strict=True):
        np.testing.assert_array_equal(np.unique(a.points, axis=0), np.unique(b.points, axis=0))
