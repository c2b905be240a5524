"""The closed-form pass over known primitive shapes equals Coal (distance and witnesses to
1e-9 m), its compiled form equals the interpreted one, and the switch hrica.fast chooses."""

from __future__ import annotations

import warnings

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
import hrica.fast
from hrica.avoidance import LinkDistanceCalculator, cell_grid, primitive_pairs
from hrica.avoidance.link_field import _field_terms, _field_terms_numpy
from hrica.exceptions import InvalidParameterError
from hrica.geometry.closest import (
    closest_segment_box,
    closest_segment_point,
    closest_segment_segment,
    distance_of,
)
from hrica.obstacles import Obstacle

needs_numba = pytest.mark.skipif(not hrica.fast.available(), reason="numba not installed")


def _coal(g1, M1, g2, M2):
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    req.gjk_tolerance = 1e-12  # Coal's default (1e-6) leaves ≈ 1e-11 m in box distances
    d = coal.distance(g1, M1, g2, M2, req, res)
    return d, res.getNearestPoint1(), res.getNearestPoint2()


def _random_shape(kind, rng):
    if kind == "sphere":
        return coal.Sphere(rng.uniform(0.01, 0.2))
    if kind == "capsule":
        return coal.Capsule(rng.uniform(0.01, 0.2), rng.uniform(0.04, 0.6))
    return coal.Box(*rng.uniform(0.04, 0.6, 3))


@pytest.mark.parametrize("kind", ["sphere", "capsule", "box"])
def test_closed_forms_equal_coal_on_random_placements(kind):
    """Capsule (and sphere) links vs sphere, capsule and box: η = δ − R − r and the witnesses
    p_O = y + R n, p_L = x − r n equal Coal's to 1e-9 m."""
    rng = np.random.default_rng(7)
    checked = 0
    for _ in range(400):
        R, c = pin.exp3(rng.normal(size=3)), rng.uniform(-0.4, 0.4, 3)
        h = 0.0 if rng.random() < 0.2 else rng.uniform(0.02, 0.3)
        r = rng.uniform(0.0, 0.1)
        a, b = c - h * R[:, 2], c + h * R[:, 2]
        M = pin.SE3(pin.exp3(rng.normal(size=3)), rng.uniform(-0.4, 0.4, 3))
        g = _random_shape(kind, rng)
        H = M.homogeneous[:3]
        if kind == "sphere":
            R_o, pair = g.radius, closest_segment_point(a, b, M.translation)
        elif kind == "capsule":
            z = g.halfLength * M.rotation[:, 2]
            R_o = g.radius
            pair = closest_segment_segment(a, b, M.translation - z, M.translation + z)
        else:
            R_o, pair = 0.0, closest_segment_box(a, b, H, g.halfSide)
        delta = distance_of(*pair)
        d = delta - R_o - r
        link = coal.Sphere(r) if h == 0.0 else coal.Capsule(r, 2 * h)
        d_c, p_o, p_l = _coal(g, M, link, pin.SE3(R, c))
        if d <= 1e-6:  # contact: handled by Coal (see the pass test)
            assert d_c <= 1e-6
            continue
        x, y = np.array(pair[:3]), np.array(pair[3:])
        n = (x - y) / delta
        assert d == pytest.approx(d_c, abs=1e-9)
        np.testing.assert_allclose(y + R_o * n, p_o, atol=1e-9)
        np.testing.assert_allclose(x - r * n, p_l, atol=1e-9)
        checked += 1
    assert checked > 150


def _random_scene(robot, rng, n_shapes=6, spread=0.35):
    state = hrica.RobotState(robot, robot.random_configuration(rng, margin=0.1))
    caps = [c for c in state.capsules() if c.joint > 0]
    obstacles = []
    for j in range(n_shapes):
        cap = caps[int(rng.integers(len(caps)))]
        centre = 0.5 * (cap.a + cap.b) + rng.uniform(-spread, spread, 3)
        M = pin.SE3(pin.exp3(rng.normal(size=3)), centre)
        kind = ("sphere", "capsule", "box")[j % 3]
        obstacles.append(Obstacle.from_shape(_random_shape(kind, rng), M, label=kind))
    return state, obstacles


@needs_numba
@pytest.mark.parametrize("name", ["panda", "dia10_left"])
def test_calculator_with_the_pass_equals_coal_contacts_included(name):
    """The compiled pass (fast on) gives the distances, witnesses, normals and ∇η of the Coal
    path (fast off) to 1e-9, on random scenes with contacts; the same pairs are in range."""
    robot = hrica.load_robot(name)
    rng = np.random.default_rng(3)
    fast_calc = LinkDistanceCalculator(robot, eta_lim=0.4)
    coal_calc = LinkDistanceCalculator(robot, eta_lim=0.4)
    contacts = in_range = 0
    for _ in range(12):
        state, obstacles = _random_scene(robot, rng)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            got = fast_calc.compute(state, obstacles)
            with hrica.fast.disabled():
                ref = coal_calc.compute(state, obstacles)
        np.testing.assert_array_equal(got.within, ref.within)
        np.testing.assert_array_equal(got.contact, ref.contact)
        np.testing.assert_allclose(got.distances, ref.distances, atol=1e-9, rtol=0)
        # Coal's default GJK tolerance in the reference: witnesses agree to ≈ 1e-8 m there
        for f in ("points_link", "points_obstacle", "gradients"):
            np.testing.assert_allclose(getattr(got, f), getattr(ref, f), atol=5e-8, rtol=0)
        far = got.within & ~got.contact & (got.distances > 1e-3)
        np.testing.assert_allclose(got.normals[far], ref.normals[far], atol=1e-6)
        contacts += int(got.contact.sum())
        in_range += int(got.within.sum())
    assert contacts >= 3 and in_range >= 40


@needs_numba
def test_compiled_pass_equals_interpreted_pass(panda):
    """The Numba compilation computes what the readable function computes (1e-15)."""
    rng = np.random.default_rng(5)
    calc = LinkDistanceCalculator(panda, eta_lim=0.5)
    for _ in range(5):
        state, obstacles = _random_scene(panda, rng, n_shapes=7)
        obstacles.append(Obstacle.from_points(rng.uniform(-0.1, 0.1, (50, 3)) + 0.5, 0.02))
        view = calc._placement_view(state)
        rows = primitive_pairs.ObstacleRows().build(obstacles)
        args = (view, calc._link_i, calc._link_f, rows, 0.5**2, 0.5, state.data.J,
                calc._support)  # fmt: skip
        shape = (len(calc.links), len(obstacles))
        outs = [(np.empty(shape, dtype=np.int8), np.empty((*shape, 10 + state.n)))
                for _ in range(2)]  # fmt: skip
        n_compiled = primitive_pairs.compiled()(*args, *outs[0])
        n_plain = primitive_pairs.primitive_pairs(*args, *outs[1])
        assert n_compiled == n_plain
        np.testing.assert_array_equal(outs[0][0], outs[1][0])
        np.testing.assert_allclose(outs[0][1], outs[1][1], atol=1e-15, rtol=0)
        plain = outs[1]
        assert (plain[0] == primitive_pairs.COAL)[:, -1].any()  # the octree goes to Coal


def test_placement_view_follows_the_state(panda):
    state = hrica.RobotState(panda)
    view = primitive_pairs.placement_view(state.collision_data.oMg)
    assert view is not None
    state.update(panda.q_home + 0.2)
    for i, M in enumerate(state.collision_data.oMg):
        np.testing.assert_array_equal(view[i, 9:], M.translation)
        np.testing.assert_array_equal(view[i, :9].reshape(3, 3, order="F"), M.rotation)


def test_shape_bounds_follow_a_moving_shape(panda):
    """A known shape has bounds (its own box); moved in place far away its pairs are free,
    moved back they are measured again — with the switch on and off alike."""
    state = hrica.RobotState(panda)
    ball = Obstacle.from_shape(coal.Sphere(0.05), pin.SE3(np.eye(3), state.ee_position + 0.1))
    np.testing.assert_array_equal(ball.bounds, [[-0.05] * 3, [0.05] * 3])
    assert Obstacle.from_shape(coal.Plane(np.array([0.0, 0.0, 1.0]), 0.0)).bounds is None
    calc = LinkDistanceCalculator(panda, eta_lim=0.3)
    for ctx in ([hrica.fast.disabled()] if not hrica.fast.available() else
                [hrica.fast.disabled(), _nothing()]):  # fmt: skip
        with ctx:
            near = calc.compute(state, [ball]).within.sum()
            ball.placement.translation = state.ee_position + np.array([5.0, 0.0, 0.0])
            assert not calc.compute(state, [ball]).within.any()
            ball.placement.translation = state.ee_position + 0.1
            assert calc.compute(state, [ball]).within.sum() == near > 0


class _nothing:
    def __enter__(self):
        return None

    def __exit__(self, *exc):
        return False


@needs_numba
def test_compiled_field_terms_equal_the_potential_definitions():
    """η ← max(η, η_min), U and s of the compiled loop equal potential() and
    potential_gradient_scale() (the numpy definitions), NaN in range rejected alike."""
    rng = np.random.default_rng(9)
    d = rng.uniform(-0.05, 0.7, (12, 5))
    inside = rng.random((12, 5)) < 0.6
    ref = _field_terms_numpy(d, inside, 5.0, 0.6, 0.02)
    from hrica.avoidance.link_field import _compiled_field_terms

    for fn in (_field_terms, _compiled_field_terms()):
        terms, sat = np.empty((3, 12, 5)), np.empty((12, 5), dtype=bool)
        assert not fn(d, inside, 5.0, 0.6, 0.02, terms, sat)
        for a, b in zip(ref[:3], terms, strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(ref[3], sat)
    d[inside.nonzero()[0][0], inside.nonzero()[1][0]] = np.nan
    with pytest.raises(InvalidParameterError, match="finite"):
        _field_terms_numpy(d, inside, 5.0, 0.6, 0.02)
    terms, sat = np.empty((3, 12, 5)), np.empty((12, 5), dtype=bool)
    assert _compiled_field_terms()(d, inside, 5.0, 0.6, 0.02, terms, sat)  # then it raises


def test_the_one_switch_chooses_the_path():
    """hrica.fast off: no compiled pass (every pair through Coal); on again: compiled."""
    with hrica.fast.disabled():
        assert primitive_pairs.compiled() is None
        assert cell_grid.compiled_grid_pairs() is None
    if hrica.fast.available() and hrica.fast.enabled():
        assert primitive_pairs.compiled() is not None


@needs_numba
def test_sphere_method_with_a_known_shape_in_contact_equals_coal_path(panda):
    """Sphere mode: a known shape touching one link (Coal's contact handling) and skipped by
    its box for the others is measured exactly, as with the switch off (no sphere fallback)."""
    state = hrica.RobotState(panda)
    cap = [c for c in state.capsules() if c.joint > 0][-1]
    ball = Obstacle.from_shape(coal.Sphere(0.1), pin.SE3(np.eye(3), 0.5 * (cap.a + cap.b)))
    cloud = Obstacle.from_points(state.ee_position + np.random.default_rng(0).normal(
        scale=0.05, size=(500, 3)) + 0.3, 0.02)  # fmt: skip
    on = LinkDistanceCalculator(panda, 0.05, distance="spheres").compute(state, [ball, cloud])
    with hrica.fast.disabled():
        off = LinkDistanceCalculator(panda, 0.05, distance="spheres").compute(state, [ball, cloud])
    assert on.contact[:, 0].any() and not on.within[:, 0].all()
    np.testing.assert_array_equal(on.methods, off.methods)
    np.testing.assert_array_equal(on.within, off.within)
    np.testing.assert_allclose(on.distances, off.distances, atol=1e-9, rtol=0)
