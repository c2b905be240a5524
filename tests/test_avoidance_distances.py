"""Link–obstacle distances: Coal vs brute force, exact gradient vs finite differences."""

from __future__ import annotations

import importlib

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
import hrica.fast
from hrica.avoidance import (
    DistanceComputationError,
    LinkDistanceCalculator,
    link_distances,
)
from hrica.obstacles import Obstacle
from hrica.robots.capsules import segment_of

# the package re-exports the function under the module's name: fetch the module itself
link_distances_mod = importlib.import_module("hrica.avoidance.link_distances")


@pytest.fixture(scope="module")
def dia10():
    return hrica.load_robot("dia10_left")


@pytest.fixture(scope="module")
def panda():
    return hrica.load_robot("panda")


def point_segment_distances(points, a, b):
    """Distance of each point (N, 3) to the segment a–b."""
    ab = b - a
    den = ab @ ab
    t = np.zeros(len(points)) if den == 0 else np.clip((points - a) @ ab / den, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def blob(rng, centre, n=3000, radius=0.12):
    """Points filling a ball: a compact sensed obstacle."""
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    return centre + d * radius * rng.uniform(0.0, 1.0, (n, 1)) ** (1 / 3)


def near_link(state, link_index, rng, gap):
    """A point at ``gap`` from the surface of capsule ``link_index`` of the state."""
    cap = state.capsules()[link_index]
    mid = 0.5 * (cap.a + cap.b)
    axis = cap.b - cap.a
    v = rng.normal(size=3)
    if np.linalg.norm(axis) > 0:
        v -= (v @ axis) / (axis @ axis) * axis
    v /= np.linalg.norm(v)
    return mid + (cap.radius + gap) * v


def fd_distance_gradient(calc, state, obstacles, q, i, k, h=1e-6):
    """Central finite differences of η_{i,k} on the manifold (pin.integrate)."""
    model = state.model
    g = np.zeros(model.nv)
    for j in range(model.nv):
        e = np.zeros(model.nv)
        e[j] = h
        state.update(pin.integrate(model, q, e))
        dp = calc.compute(state, obstacles).distances[i, k]
        state.update(pin.integrate(model, q, -e))
        dm = calc.compute(state, obstacles).distances[i, k]
        g[j] = (dp - dm) / (2 * h)
    state.update(q)
    return g


@pytest.mark.parametrize("name", ["dia10_left", "dia10", "panda"])  # dia10: a tree (two arms)
def test_distance_gradient_matches_finite_differences_for_known_shapes(name):
    robot = hrica.load_robot(name)
    rng = np.random.default_rng(1)
    state = hrica.RobotState(robot)
    calc = LinkDistanceCalculator(robot, 0.6, warm_start=False)
    checked = 0
    for _ in range(3):
        q = robot.random_configuration(rng, margin=0.2)
        state.update(q)
        obstacles = [
            Obstacle.from_shape(
                coal.Sphere(0.05), pin.SE3(np.eye(3), near_link(state, li, rng, 0.1))
            )
            for li in (len(state.capsules()) - 1, len(state.capsules()) // 2)
        ]
        res = calc.compute(state, obstacles)
        for i, k in zip(*np.nonzero(res.within & ~res.contact), strict=True):
            fd = fd_distance_gradient(calc, state, obstacles, q, i, k)
            np.testing.assert_allclose(res.gradients[i, k], fd, atol=1e-5)
            checked += 1
    assert checked >= 6


def test_distance_gradient_matches_finite_differences_against_an_octree(dia10):
    rng = np.random.default_rng(2)
    state = hrica.RobotState(dia10)
    calc = LinkDistanceCalculator(dia10, 0.6, warm_start=False)
    checked = 0
    for _ in range(3):
        q = dia10.random_configuration(rng, margin=0.2)
        state.update(q)
        obs = Obstacle.from_points(blob(rng, near_link(state, 3, rng, 0.25)), 0.02)
        res = calc.compute(state, [obs])
        for i in np.flatnonzero(res.within[:, 0] & ~res.contact[:, 0]):
            fd = fd_distance_gradient(calc, state, [obs], q, i, 0, h=1e-7)
            # the octree distance is piecewise smooth (cell boxes): equal away from switches
            np.testing.assert_allclose(res.gradients[i, 0], fd, atol=1e-4)
            checked += 1
    assert checked >= 3


@pytest.mark.parametrize("name", ["dia10_left", "panda"])
def test_octree_distance_never_exceeds_brute_force_and_stays_within_cell_bound(name):
    robot = hrica.load_robot(name)
    rng = np.random.default_rng(3)
    state = hrica.RobotState(robot)
    res_m = 0.02
    checked = 0
    for _ in range(4):
        state.update(robot.random_configuration(rng, margin=0.1))
        pts = blob(rng, near_link(state, len(state.capsules()) - 1, rng, 0.2))
        obs = Obstacle.from_points(pts, res_m)
        out = link_distances(state, [obs], eta_lim=0.6)
        for i, link in enumerate(out.links):
            go = robot.collision_model.geometryObjects[link.geometry]
            a, b, r = segment_of(go.geometry, state.geometry_placement(link.geometry))
            brute = float(point_segment_distances(pts, a, b).min()) - r
            if brute >= 0.6:
                assert not out.within[i, 0] or out.distances[i, 0] <= brute
                continue
            if brute <= 0.0:
                continue
            assert out.within[i, 0]
            d = out.distances[i, 0]
            assert d <= brute + 1e-9
            assert d >= brute - res_m * np.sqrt(3) - 1e-9
            checked += 1
    assert checked >= 4


@pytest.mark.parametrize("name", ["dia10_left", "panda"])
def test_axis_queries_equal_coal_full_capsule_distances(name):
    """Links are queried as their axis segments (η = η_axis − r): the same η and witness as
    Coal's own query of the full capsule, for octrees and known shapes alike."""
    robot = hrica.load_robot(name)
    rng = np.random.default_rng(11)
    state = hrica.RobotState(robot)
    calc = LinkDistanceCalculator(robot, eta_lim=0.6)
    checked = 0
    for _ in range(6):
        state.update(robot.random_configuration(rng, margin=0.1))
        centre = near_link(state, int(rng.integers(len(state.capsules()))), rng, 0.1)
        obstacles = [
            Obstacle.from_points(blob(rng, centre), 0.02),
            Obstacle.from_shape(coal.Box(0.2, 0.3, 0.1), pin.SE3(np.eye(3), centre + 0.2)),
        ]
        out = calc.compute(state, obstacles)
        for i, link in enumerate(out.links):
            geom = robot.collision_model.geometryObjects[link.geometry].geometry
            for k, obs in enumerate(obstacles):
                res = coal.DistanceResult()
                req = coal.DistanceRequest()
                if not obs.is_sensed:  # the closed form is exact: Coal's GJK to 1e-12
                    req.gjk_tolerance = 1e-12
                d = coal.distance(
                    obs.geometry, obs.placement, geom,
                    state.geometry_placement(link.geometry), req, res,
                )  # fmt: skip
                if not 0.0 < d < 0.6:
                    assert out.within[i, k] == (d < 0.6)
                    continue
                assert out.within[i, k]
                assert out.distances[i, k] == pytest.approx(d, abs=1e-9)
                pl, po = out.points_link[i, k], out.points_obstacle[i, k]
                if np.allclose(pl, res.getNearestPoint2(), atol=1e-7):
                    checked += 1
                    continue
                # several closest pairs (a capsule parallel to a box face or to a row of
                # octree cells): ours is another one of them (on both surfaces, d apart)
                a, b, r = segment_of(geom, state.geometry_placement(link.geometry))
                assert float(point_segment_distances(pl[None], a, b)[0]) == pytest.approx(r)
                if isinstance(obs.geometry, coal.Box):
                    local = obs.placement.actInv(po)
                    assert np.all(np.abs(local) <= obs.geometry.halfSide + 1e-12)
                else:  # on an occupied cell: the one inside the obstacle's side of p_O
                    res_m = obs.resolution
                    key = np.floor((po - 0.5 * res_m * out.normals[i, k]) / res_m)
                    assert (np.floor(obs.points / res_m) == key).all(axis=1).any()
                assert np.linalg.norm(pl - po) == pytest.approx(d, abs=1e-9)
                checked += 1
    assert checked >= 10


def test_witness_points_normal_and_distance_are_consistent(dia10):
    rng = np.random.default_rng(4)
    state = hrica.RobotState(dia10)
    obs = Obstacle.from_points(blob(rng, near_link(state, 2, rng, 0.15)), 0.02)
    out = link_distances(state, [obs])
    i = np.flatnonzero(out.within[:, 0])
    assert len(i) > 0
    diff = out.points_link[i, 0] - out.points_obstacle[i, 0]
    np.testing.assert_allclose(diff, out.distances[i, 0][:, None] * out.normals[i, 0], atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(out.normals[i, 0], axis=1), 1.0, atol=1e-12)


def test_known_sphere_distance_is_exact_and_labels_are_not_swapped(dia10):
    state = hrica.RobotState(dia10)
    cap = state.capsules()[-1]
    rng = np.random.default_rng(5)
    centre = near_link(state, len(state.capsules()) - 1, rng, 0.2 + 0.05)
    obs = Obstacle.from_shape(coal.Sphere(0.05), pin.SE3(np.eye(3), centre))
    out = link_distances(state, [obs])
    i = [link.geometry for link in out.links].index(cap.geometry)
    expected = point_segment_distances(centre[None], cap.a, cap.b)[0] - cap.radius - 0.05
    assert out.distances[i, 0] == pytest.approx(expected, abs=1e-7)
    assert np.linalg.norm(out.points_obstacle[i, 0] - centre) == pytest.approx(0.05, abs=1e-7)
    assert point_segment_distances(out.points_link[i, 0][None], cap.a, cap.b)[0] == pytest.approx(
        cap.radius, abs=1e-7
    )


def test_seeded_warm_started_and_unseeded_queries_agree(dia10):
    rng = np.random.default_rng(6)
    state = hrica.RobotState(dia10)
    obs = Obstacle.from_points(blob(rng, near_link(state, 3, rng, 0.1), n=5000, radius=0.2), 0.02)
    warm = LinkDistanceCalculator(dia10, 0.6)
    cold = LinkDistanceCalculator(dia10, 0.6, seed_cutoff=False)
    for t in range(6):
        state.update(dia10.q_home + 0.02 * t)
        a, b = warm.compute(state, [obs]), cold.compute(state, [obs])
        np.testing.assert_array_equal(a.within, b.within)
        np.testing.assert_allclose(a.distances, b.distances, atol=1e-9)
        np.testing.assert_allclose(a.gradients, b.gradients, atol=1e-9)


def test_free_pairs_report_the_cutoff_and_no_witness(dia10):
    state = hrica.RobotState(dia10)
    far = Obstacle.from_points(np.array([[5.0, 5.0, 1.0], [5.1, 5.0, 1.0]]), 0.02)
    out = link_distances(state, [far], eta_lim=0.6)
    assert not out.within.any()
    np.testing.assert_array_equal(out.distances, 0.6)
    assert not out.gradients.any()


def test_static_base_is_skipped_and_reported(dia10):
    calc = LinkDistanceCalculator(dia10)
    assert "base_link_0" in calc.skipped
    assert all(link.joint > 0 for link in calc.links)
    assert len(calc.links) + len(calc.skipped) == len(dia10.collision_model.geometryObjects)


def test_contact_is_flagged_finite_and_does_not_leak_into_the_next_query(dia10):
    state = hrica.RobotState(dia10)
    cap = state.capsules()[-1]
    rng = np.random.default_rng(7)
    inside = blob(rng, 0.5 * (cap.a + cap.b), n=2000, radius=0.1)
    calc = LinkDistanceCalculator(dia10)
    out = calc.compute(state, [Obstacle.from_points(inside, 0.02)])
    assert out.contact.any()
    for arr in (out.distances, out.normals, out.gradients, out.points_link):
        assert np.all(np.isfinite(arr))
    c = np.flatnonzero(out.contact[:, 0])
    np.testing.assert_allclose(np.linalg.norm(out.normals[c, 0], axis=1), 1.0)
    # the same calculator, an obstacle far away: no stale negative distance
    far = Obstacle.from_points(0.5 * (cap.a + cap.b) + np.array([[0.0, 0.0, 0.45]]), 0.02)
    out2 = calc.compute(state, [far])
    assert (out2.distances > 0).all()


def test_empty_obstacle_list_gives_empty_arrays(dia10):
    out = link_distances(hrica.RobotState(dia10), [])
    assert out.distances.shape == (len(out.links), 0)
    assert out.min_distance == 0.6


def test_coal_failure_falls_back_to_spheres_with_a_warning(dia10, monkeypatch):
    """On the Coal path (hrica.fast off; with it on, octrees and primitives never reach Coal
    away from contact)."""
    with hrica.fast.disabled():
        _coal_failure_falls_back(dia10, monkeypatch)


def _coal_failure_falls_back(dia10, monkeypatch):
    state = hrica.RobotState(dia10)
    rng = np.random.default_rng(8)
    obs = Obstacle.from_points(blob(rng, near_link(state, 3, rng, 0.2)), 0.02)
    expected = link_distances(state, [obs], distance="spheres")

    def broken(*args, **kwargs):
        raise RuntimeError("simulated Coal failure")

    monkeypatch.setattr(link_distances_mod.coal, "distance", broken)
    with pytest.warns(RuntimeWarning, match="sphere fallback"):
        out = link_distances(state, [obs])
    assert (out.methods == "spheres").all()
    np.testing.assert_allclose(out.distances, expected.distances)
    known = Obstacle.from_shape(coal.Sphere(0.1), pin.SE3(np.eye(3), np.array([0.5, 0.5, 1.2])))
    with pytest.raises(DistanceComputationError, match="simulated Coal failure"):
        link_distances(state, [known])


def test_sphere_distance_matches_brute_force_over_spheres_and_is_conservative(dia10):
    rng = np.random.default_rng(9)
    state = hrica.RobotState(dia10)
    checked = 0
    for _ in range(3):
        state.update(dia10.random_configuration(rng, margin=0.2))
        pts = blob(rng, near_link(state, 3, rng, 0.2))
        obs = Obstacle.from_points(pts, 0.02)
        calc = LinkDistanceCalculator(dia10, 0.6, distance="spheres", lam=4)
        out = calc.compute(state, [obs])
        for i, link in enumerate(out.links):
            go = dia10.collision_model.geometryObjects[link.geometry]
            a, b, r = segment_of(go.geometry, state.geometry_placement(link.geometry))
            sp = hrica.perception.link_spheres(a, b, r, 4)
            brute = min(np.linalg.norm(pts - c, axis=1).min() for c in sp.centres) - sp.radius
            if brute >= 0.6:
                assert not out.within[i, 0]
                continue
            assert out.distances[i, 0] == pytest.approx(brute, abs=1e-12)
            capsule = point_segment_distances(pts, a, b).min() - r
            assert out.distances[i, 0] <= capsule + 1e-12
            checked += 1
    assert checked >= 3


def test_sphere_gradient_is_the_centre_jacobian_times_the_normal(dia10):
    rng = np.random.default_rng(10)
    state = hrica.RobotState(dia10)
    obs = Obstacle.from_points(blob(rng, near_link(state, 3, rng, 0.2), n=500), 0.02)
    calc = LinkDistanceCalculator(dia10, 0.6, distance="spheres", lam=3, warm_start=False)
    q = state.q.copy()
    out = calc.compute(state, [obs])
    for i in np.flatnonzero(out.within[:, 0]):
        fd = fd_distance_gradient(calc, state, [obs], q, i, 0)
        np.testing.assert_allclose(out.gradients[i, 0], fd, atol=1e-5)


def test_sphere_mode_measures_known_shapes_with_coal(dia10):
    state = hrica.RobotState(dia10)
    known = Obstacle.from_shape(
        coal.Box(0.2, 0.2, 0.2), pin.SE3(np.eye(3), state.ee_position + np.array([0.0, 0.0, 0.3]))
    )
    out = link_distances(state, [known], distance="spheres")
    assert (out.methods == "exact").all()
    assert out.within.any()


def test_bad_inputs_raise_hrica_errors(dia10):
    state = hrica.RobotState(dia10)
    with pytest.raises(hrica.InvalidParameterError, match="exact, spheres"):
        LinkDistanceCalculator(dia10, distance="mesh")
    with pytest.raises(hrica.InvalidParameterError, match="eta_lim"):
        LinkDistanceCalculator(dia10, eta_lim=0.0)
    with pytest.raises(hrica.InvalidParameterError, match="Obstacle"):
        link_distances(state, [np.zeros((3, 3))])
    panda_state = hrica.RobotState(hrica.load_robot("panda"))
    with pytest.raises(hrica.InvalidParameterError, match="robot"):
        LinkDistanceCalculator(dia10).compute(panda_state, [])


def test_obstacle_bounds_contain_every_octree_cell():
    rng = np.random.default_rng(11)
    for res in (0.02, 0.05):
        obs = Obstacle.from_points(rng.normal(0.0, 0.3, (4000, 3)) + np.array([1.0, 0.5, 1.0]), res)
        cells = np.asarray(obs.geometry.toBoxes())  # centre (3), side, occupancy, threshold
        lo = cells[:, :3] - cells[:, 3:4] / 2
        hi = cells[:, :3] + cells[:, 3:4] / 2
        assert (lo >= obs.bounds[0] - 1e-12).all() and (hi <= obs.bounds[1] + 1e-12).all()


@pytest.mark.parametrize("compiled", [False, True])
def test_skipping_pairs_by_bounding_box_changes_no_result(dia10, monkeypatch, compiled):
    """The box test only skips queries Coal (or the compiled cell search) would answer with
    "nothing closer than η_lim"."""
    if compiled and not hrica.fast.available():
        pytest.skip("numba not installed")
    if compiled:
        _skipping_changes_nothing(dia10, monkeypatch, compiled)
    else:
        with hrica.fast.disabled():
            _skipping_changes_nothing(dia10, monkeypatch, compiled)


def _skipping_changes_nothing(dia10, monkeypatch, compiled):
    import copy

    rng = np.random.default_rng(12)
    state = hrica.RobotState(dia10)
    obstacles = []
    for j, gap in enumerate((0.05, 0.3, 0.58, 0.62, 0.9)):  # around the cutoff too
        pts = blob(rng, near_link(state, j % len(state.capsules()), rng, gap + 0.1), 800, 0.1)
        obstacles.append(Obstacle.from_points(pts, 0.02, label=f"blob {j}"))
    far = Obstacle.from_points(np.array([[5.0, 5.0, 1.0]]), 0.02)
    moved = Obstacle.from_points(obstacles[1].points - np.array([0.3, 0.0, 0.0]), 0.02)
    moved.placement = pin.SE3(pin.exp3(np.array([0.0, 0.0, 0.3])), np.array([0.3, 0.0, 0.0]))
    obstacles += [far, moved]
    unbounded = [copy.copy(o) for o in obstacles]
    for o in unbounded:
        o.bounds = None
    with_box, without = LinkDistanceCalculator(dia10), LinkDistanceCalculator(dia10)
    ee_box, ee_without = (
        hrica.avoidance.EndEffectorRepulsion(),
        hrica.avoidance.EndEffectorRepulsion(),
    )
    for t in range(8):
        state.update(dia10.q_home + 0.05 * np.sin(t) * np.linspace(1, -1, dia10.nq))
        a, b = with_box.compute(state, obstacles), without.compute(state, unbounded)
        for name, x, y in zip(a._fields, a, b, strict=True):
            if isinstance(x, np.ndarray):
                np.testing.assert_array_equal(x, y, err_msg=name)
        ra, rb = ee_box.compute(state, obstacles), ee_without.compute(state, unbounded)
        for name, x, y in zip(ra._fields, ra, rb, strict=True):
            np.testing.assert_array_equal(x, y, err_msg=name)
    assert a.within.any() and not a.within.all()
    if compiled:
        return
    # and it does skip: fewer Coal queries with the boxes than without
    calls = []
    real = link_distances_mod.coal.distance

    def counting(*args):
        calls.append(args[0])
        return real(*args)

    monkeypatch.setattr(link_distances_mod.coal, "distance", counting)
    with_box.compute(state, obstacles)
    n_box = len(calls)
    without.compute(state, unbounded)
    assert n_box < len(calls) - n_box


def test_obstacle_bounds_are_validated():
    with pytest.raises(hrica.InvalidParameterError, match="bounds"):
        Obstacle(coal.Sphere(0.1), bounds=np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 1.0]]))
    with pytest.raises(hrica.InvalidParameterError, match="bounds"):
        Obstacle(coal.Sphere(0.1), bounds=np.zeros(3))
