"""End-effector repulsion (eqs 18–21) and the velocity-aware escape."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica.avoidance import EndEffectorRepulsion, repulsion_magnitude
from hrica.obstacles import Obstacle


@pytest.fixture(scope="module")
def state():
    return hrica.RobotState(hrica.load_robot("dia10_left"))


def ball(centre, radius=0.05, velocity=None):
    return Obstacle.from_shape(
        coal.Sphere(radius), pin.SE3(np.eye(3), np.asarray(centre, float)), velocity=velocity
    )


def test_eq19_limits_stated_in_the_paper():
    v_max, rho, b = 0.35, 0.6, 9.0
    assert repulsion_magnitude(0.0, v_max, rho, b) == pytest.approx(v_max / (1 + np.exp(-b)))
    assert repulsion_magnitude(rho, v_max, rho, b) == pytest.approx(v_max / (1 + np.exp(b)))
    assert repulsion_magnitude(rho / 2, v_max, rho, b) == pytest.approx(v_max / 2)
    assert repulsion_magnitude(50.0, v_max, rho, b) == pytest.approx(0.0, abs=1e-300)
    eta = np.linspace(0.0, 1.0, 50)
    assert np.all(np.diff(repulsion_magnitude(eta, v_max, rho, b)) < 0)


def test_eq19_clamps_contact_to_the_largest_magnitude_and_rejects_nan():
    assert repulsion_magnitude(-0.1) == repulsion_magnitude(0.0)
    with pytest.raises(hrica.InvalidParameterError):
        repulsion_magnitude(np.nan)
    with pytest.raises(hrica.InvalidParameterError, match="rho"):
        repulsion_magnitude(0.1, rho=0.0)


def test_single_obstacle_pushes_away_along_the_normal_with_eq19_magnitude(state):
    p = state.ee_position
    obs = ball(p + np.array([0.3, 0.0, 0.0]))
    res = EndEffectorRepulsion(ee_radius=0.05).compute(state, [obs])
    eta = 0.3 - 0.05 - 0.05
    assert res.distances[0] == pytest.approx(eta, abs=1e-7)
    np.testing.assert_allclose(res.f_r, [-repulsion_magnitude(eta), 0.0, 0.0], atol=1e-9)
    assert res.closest == 0


def test_direction_from_the_sum_and_magnitude_from_the_closest(state):
    p = state.ee_position
    near, far = ball(p + np.array([0.2, 0.0, 0.0])), ball(p + np.array([0.0, 0.35, 0.0]))
    res = EndEffectorRepulsion().compute(state, [far, near])
    assert res.closest == 1
    f_i = repulsion_magnitude(res.distances)[:, None] * res.normals
    np.testing.assert_allclose(res.f_i, f_i.sum(axis=0), atol=1e-12)
    assert np.linalg.norm(res.f_r) == pytest.approx(repulsion_magnitude(res.distances[1]))
    np.testing.assert_allclose(
        res.f_r / np.linalg.norm(res.f_r), f_i.sum(0) / np.linalg.norm(f_i.sum(0))
    )


def test_out_of_range_obstacles_give_no_repulsion(state):
    res = EndEffectorRepulsion().compute(
        state, [ball(state.ee_position + np.array([2.0, 0.0, 0.0]))]
    )
    np.testing.assert_array_equal(res.f_r, 0.0)
    assert res.closest == -1 and not res.within.any()
    empty = EndEffectorRepulsion().compute(state, [])
    np.testing.assert_array_equal(empty.f_r, 0.0)


def test_contact_gives_finite_maximal_repulsion_away_from_the_centroid(state):
    p = state.ee_position
    pts = p + np.random.default_rng(0).uniform(-0.1, 0.1, (2000, 3)) + [0.05, 0.0, 0.0]
    res = EndEffectorRepulsion().compute(state, [Obstacle.from_points(pts, 0.02)])
    assert res.contact[0]
    assert np.all(np.isfinite(res.f_r))
    assert np.linalg.norm(res.f_r) == pytest.approx(repulsion_magnitude(0.0))
    assert res.f_r[0] < 0  # the centroid is on +x


def test_velocity_aware_escape_turns_normal_to_a_fast_obstacle_velocity(state):
    p = state.ee_position
    # obstacle in front-left, moving fast along -x toward the end effector
    obs = ball(p + np.array([0.25, 0.1, 0.0]), velocity=[-1.5, 0.0, 0.0])
    plain = EndEffectorRepulsion().compute(state, [obs])
    aware = EndEffectorRepulsion(velocity_aware=True).compute(state, [obs])
    v = np.array([-1.0, 0.0, 0.0])
    assert aware.escape_weights[0] > 0.99
    assert abs(aware.directions[0] @ v) < 0.01  # ≈ normal to the obstacle velocity
    assert abs(plain.directions[0] @ v) > 0.5
    assert aware.directions[0] @ aware.normals[0] > 0  # never toward the obstacle
    assert np.linalg.norm(aware.f_r) == pytest.approx(np.linalg.norm(plain.f_r))


def test_velocity_aware_escape_keeps_retraction_for_slow_or_receding_obstacles(state):
    p = state.ee_position
    receding = ball(p + np.array([0.25, 0.1, 0.0]), velocity=[1.0, 0.0, 0.0])
    res = EndEffectorRepulsion(velocity_aware=True).compute(state, [receding])
    assert res.escape_weights[0] < 1e-3
    np.testing.assert_allclose(res.directions[0], res.normals[0], atol=1e-3)


def test_ee_parameters_are_validated():
    with pytest.raises(hrica.InvalidParameterError, match="rho_bar"):
        EndEffectorRepulsion(rho=0.6, rho_bar=0.5)
    with pytest.raises(hrica.InvalidParameterError, match="v_max"):
        EndEffectorRepulsion(v_max=-1)


def test_eq19_and_the_escape_weight_are_one_logistic_without_overflow():
    """σ(x) = 1/(1 + e^x) is the sigmoid of eq 19 and of the escape weight w(a): finite at
    |x| = 1000 (where e^x overflows), 1/2 at x = 0, and w(a) crosses 1/2 at a = V̇_r,max / 2."""
    from hrica.avoidance.repulsion import logistic

    x = np.array([-1000.0, -5.0, 0.0, 2.0, 1000.0])
    with np.errstate(over="raise"):
        got = logistic(x)
    np.testing.assert_allclose(got[1:4], 1.0 / (1.0 + np.exp(x[1:4])), rtol=1e-15)
    assert got[0] == 1.0 and got[4] == 0.0 and got[2] == 0.5
    eta = np.linspace(0.0, 0.6, 7)
    np.testing.assert_array_equal(
        repulsion_magnitude(eta, 0.35, 0.6, 9.0), 0.35 * logistic((eta * (2 / 0.6) - 1) * 9.0)
    )
    rep = EndEffectorRepulsion(vdot_max=1.2, c=7.0)
    assert rep.escape_weight(0.6) == pytest.approx(0.5, abs=1e-15)
    assert rep.escape_weight(0.0) == pytest.approx(1.0 / (1.0 + np.exp(7.0)), rel=1e-14)


def test_scalar_magnitude_of_the_compiled_cycle_equals_eq19():
    """magnitude_of (one float, the compiled cycle's form) equals repulsion_magnitude, the
    definition, interpreted and compiled."""
    from hrica.avoidance.repulsion import magnitude_of

    etas = np.concatenate([[-0.1, 0.0, 0.3, 0.6, 5.0, 500.0], np.linspace(-0.05, 1.0, 50)])
    want = repulsion_magnitude(etas, 0.35, 0.6, 9.0)
    mine = np.array([magnitude_of(float(e), 0.35, 0.6, 9.0) for e in etas])
    np.testing.assert_allclose(mine, want, rtol=1e-14)
    numba = pytest.importorskip("numba")
    jit = numba.njit(magnitude_of)
    np.testing.assert_allclose([jit(float(e), 0.35, 0.6, 9.0) for e in etas], want, rtol=1e-14)


def test_resultant_is_eqs_20_21():
    """f_i = Σ v_mag d_k over the obstacles in range; f_r has the closest one's magnitude
    along f_i; nothing in range gives zeros and −1."""
    from hrica.avoidance.repulsion import resultant

    rng = np.random.default_rng(3)
    d = rng.normal(size=(5, 3))
    d /= np.linalg.norm(d, axis=1)[:, None]
    within = np.array([True, False, True, True, False])
    eta = np.array([0.3, 0.01, 0.2, 0.2, 0.05])
    mags = repulsion_magnitude(eta)
    f = np.empty(6)
    assert resultant(within, eta, d, mags, f) == 2  # the first of the tie 0.2
    f_i = (mags[within, None] * d[within]).sum(axis=0)
    np.testing.assert_allclose(f[:3], f_i, rtol=1e-15)
    np.testing.assert_allclose(f[3:], mags[2] * f_i / np.linalg.norm(f_i), rtol=1e-15)
    assert resultant(np.zeros(5, bool), eta, d, mags, f) == -1
    assert not f.any()


def test_ee_distance_equals_coal_full_sphere_distance_to_an_octree(state):
    """The end-effector sphere is queried as its centre (η_E = η_centre − r_E): the same η and
    obstacle witness as Coal's query of the full sphere."""
    rng = np.random.default_rng(5)
    p = state.ee_position
    for gap in (0.08, 0.2, 0.4):
        d = rng.normal(size=(2000, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        pts = p + np.array([gap + 0.15, 0.0, 0.0]) + 0.1 * d * rng.uniform(0, 1, (2000, 1))
        obs = Obstacle.from_points(pts, 0.02)
        got = EndEffectorRepulsion(ee_radius=0.05).compute(state, [obs])
        res = coal.DistanceResult()
        want = coal.distance(
            obs.geometry, obs.placement, coal.Sphere(0.05), coal.Transform3s(np.eye(3), p),
            coal.DistanceRequest(), res,
        )  # fmt: skip
        assert got.within[0]
        assert got.distances[0] == pytest.approx(want, abs=1e-9)
        np.testing.assert_allclose(got.points_obstacle[0], res.getNearestPoint1(), atol=1e-9)


def test_ee_distance_taken_from_the_wrist_axis_equals_a_new_point_query(monkeypatch):
    """The DIA10's flange point ends the wrist link's axis: when that link's witness is the
    flange point, the end-effector distance comes from it without a Coal query, and equals
    Coal's own query of the end-effector sphere."""
    from hrica.avoidance import LinkDistanceCalculator

    robot = hrica.load_robot("dia10_left")
    state = hrica.RobotState(robot)
    rng = np.random.default_rng(8)
    calc = LinkDistanceCalculator(robot, 0.6)
    shortcut, queried = EndEffectorRepulsion(), EndEffectorRepulsion()
    calls = []
    real = coal.distance

    def counting(*args):
        calls.append(args)
        return real(*args)

    used = 0
    for _ in range(12):
        state.update(robot.q_home + rng.normal(0.0, 0.05, robot.nq))
        p, tool = state.ee_position, state.ee_rotation[:, 0]
        d = rng.normal(size=(3000, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        centre = p + 0.3 * tool + rng.normal(0.0, 0.05, 3)  # ahead of the tool
        obs = Obstacle.from_points(centre + 0.1 * d * rng.uniform(0, 1, (3000, 1)), 0.02)
        dist = calc.compute(state, [obs])
        monkeypatch.setattr(coal, "distance", counting)
        calls.clear()
        a = shortcut.compute(state, [obs], dist)
        monkeypatch.setattr(coal, "distance", real)
        b = queried.compute(state, [obs])
        used += not calls
        assert a.within[0] == b.within[0]
        assert a.distances[0] == pytest.approx(b.distances[0], abs=1e-9)
        np.testing.assert_allclose(a.f_r, b.f_r, atol=1e-9)
    assert used >= 4  # the shortcut was taken (no Coal query) in several of the cases


@pytest.mark.parametrize("res", [0.02, 0.05, 0.013])
def test_octree_leaves_are_cells_of_the_grid_the_wrist_shortcut_assumes(res):
    """The end-effector shortcut finds the witness cell on the grid (j + ½)·res: every leaf of
    a Coal octree is such a cell, also where a dense block could have been merged."""
    rng = np.random.default_rng(3)
    pts = np.vstack([rng.normal(0, 0.4, (3000, 3)), rng.uniform(0.5, 0.7, (60000, 3))])
    boxes = np.asarray(coal.makeOctree(pts, res).toBoxes())
    np.testing.assert_allclose(boxes[:, 3], res, rtol=1e-12)
    j = boxes[:, :3] / res - 0.5
    np.testing.assert_allclose(j, np.round(j), atol=1e-9)
