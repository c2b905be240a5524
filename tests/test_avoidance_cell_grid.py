"""The compiled cell search measures what Coal measures against the octree (1e-9 m)."""

from __future__ import annotations

import warnings

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
import hrica.fast
from hrica.avoidance import LinkDistanceCalculator, cell_grid
from hrica.bench.avoidance import human_cloud
from hrica.obstacles import Obstacle

pytestmark = pytest.mark.skipif(not hrica.fast.available(), reason="numba not installed")


@pytest.fixture(scope="module")
def person():
    rng = np.random.default_rng(21)
    return Obstacle.from_points(human_cloud(20_000, (0.0, 0.0, 0.0), rng), 0.02, label="person")


def test_grid_holds_the_cells_of_the_points(person):
    """One occupied cell per key ⌊p / res⌋ (octomap's), bricks with tight boxes."""
    grid = cell_grid.cell_grid(person)
    keys = np.unique(np.floor(person.points * (1.0 / 0.02)).astype(np.int64), axis=0)
    assert int(grid.occ.sum()) == len(keys) == int(grid.bricks[:, 0].sum())
    idx = keys - grid.k0
    assert grid.occ[idx[:, 0], idx[:, 1], idx[:, 2]].all()
    assert cell_grid.cell_grid(person) is grid  # built once
    with hrica.fast.disabled():  # the readable builder gives the same grid
        plain = cell_grid.build_grid(person.points, 0.02)
    np.testing.assert_array_equal(plain.occ, grid.occ)
    np.testing.assert_array_equal(plain.bricks, grid.bricks)
    np.testing.assert_array_equal(plain.boxes, grid.boxes)


def test_grid_is_not_used_for_a_foreign_octree_or_a_moved_one(person):
    rng = np.random.default_rng(2)
    other = coal.makeOctree(rng.uniform(0, 1, (100, 3)), 0.05)
    wrong = Obstacle(other, points=person.points, resolution=0.02)
    assert cell_grid.cell_grid(wrong) is None  # another resolution than its points'
    moved = Obstacle(person.geometry, pin.SE3(np.eye(3), np.ones(3)), points=person.points,
                     resolution=0.02)  # fmt: skip
    assert cell_grid.cell_grid(moved) is None


def _link(rng, centre):
    R = pin.exp3(rng.normal(size=3))
    h, r = rng.uniform(0.0, 0.3), rng.uniform(0.0, 0.08)
    G = np.zeros((1, 12))
    G[0, :9], G[0, 9:] = R.ravel(order="F"), centre
    return pin.SE3(R, centre), h, r, G


@pytest.mark.parametrize("kernel_kind", ["compiled", "interpreted"])
def test_cell_search_equals_coal_on_random_axes(person, kernel_kind):
    """η and p_O of the cell search equal Coal's seeded octree query of the capsule axis
    (obstacle first) to 1e-9 m; free and contact exactly where Coal says so."""
    rng = np.random.default_rng(4 if kernel_kind == "compiled" else 5)
    grid = cell_grid.cell_grid(person)
    kernel = cell_grid.compiled_grid_pairs() if kernel_kind == "compiled" else cell_grid.grid_pairs
    hits = frees = 0
    for trial in range(150 if kernel_kind == "compiled" else 25):
        M, h, r, G = _link(rng, person.points[rng.integers(len(person.points))] +
                           rng.uniform(-0.9, 0.9, 3))  # fmt: skip
        status = np.full((1, 1), 2, dtype=np.int8)
        buf = np.zeros((1, 1, 10))
        buf[0, 0, 0] = 0.6
        prev = np.full((1, 3), np.nan)
        if trial % 2:  # a warm bound: any point of the cloud
            prev[0] = person.points[rng.integers(len(person.points))]
        kernel(G, np.zeros((1, 2), dtype=np.int64), np.array([[h, r, r, 1.0]]), 0, grid.occ,
               grid.k0, grid.res, grid.bricks, grid.boxes, 0.6, prev, status, buf,
               np.zeros((6, 0)), np.zeros((1, 0)))  # fmt: skip
        out = [buf[:, :, 0], buf[:, :, 1:4], buf[:, :, 4:7], buf[:, :, 7:10]]
        req, res = coal.DistanceRequest(), coal.DistanceResult()
        req.gjk_tolerance = 1e-12  # the default (1e-6) leaves up to ≈ 3e-7 m per cell
        res.min_distance = 0.6 + r
        d = coal.distance(person.geometry, person.placement, coal.Capsule(0.0, 2 * h), M,
                          req, res) - r  # fmt: skip
        in_range = np.isfinite(res.getNearestPoint1()).all() and d < 0.6
        if status[0, 0] == 1:
            assert in_range
            assert out[0][0, 0] == pytest.approx(d, abs=1e-9)
            po = out[2][0, 0]
            if not np.allclose(po, res.getNearestPoint1(), atol=1e-9):  # an equally close cell
                key = np.floor((po - 0.5 * 0.02 * out[3][0, 0]) / 0.02)
                assert (np.floor(person.points / 0.02) == key).all(axis=1).any()
            hits += 1
        elif status[0, 0] == 0:
            assert not in_range or d >= 0.6 - 1e-9
            frees += 1
        else:
            assert d <= 1e-9  # contact: left to Coal
    assert hits > 5 and frees > 2


def test_calculator_with_the_cell_search_equals_coal_contacts_included(dia10_left):
    """The whole link distance computation with the switch on (cell search) and off (Coal):
    the same pairs in range and in contact, η to Coal's default GJK tolerance."""
    rng = np.random.default_rng(12)
    on, off = LinkDistanceCalculator(dia10_left, 0.5), LinkDistanceCalculator(dia10_left, 0.5)
    contacts = in_range = 0
    for _ in range(10):
        state = hrica.RobotState(dia10_left, dia10_left.random_configuration(rng, margin=0.1))
        caps = [c for c in state.capsules() if c.joint > 0]
        cap = caps[int(rng.integers(len(caps)))]
        centre = 0.5 * (cap.a + cap.b) + rng.uniform(-0.25, 0.25, 3)
        obs = [Obstacle.from_points(centre + rng.normal(scale=0.08, size=(3000, 3)), 0.02)]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            got = on.compute(state, obs)
            with hrica.fast.disabled():
                ref = off.compute(state, obs)
        np.testing.assert_array_equal(got.within, ref.within)
        np.testing.assert_array_equal(got.contact, ref.contact)
        # the reference is Coal at its default GJK tolerance: ≈ 3e-7 m per cell at worst
        np.testing.assert_allclose(got.distances, ref.distances, atol=1e-6, rtol=0)
        same = np.all(np.abs(got.points_obstacle - ref.points_obstacle) < 1e-6, axis=2)
        np.testing.assert_allclose(got.gradients[same], ref.gradients[same], atol=1e-6)
        assert same[got.within].mean() > 0.8  # ties (equally close cells) are rare
        contacts += int(got.contact.sum())
        in_range += int(got.within.sum())
    assert contacts >= 1 and in_range >= 20
