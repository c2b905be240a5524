"""The link potential field (eqs 16–17): formulas, gradients, sign of the null-space step."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica.avoidance import LinkPotentialField, potential, potential_gradient_scale
from hrica.obstacles import Obstacle


@pytest.fixture(scope="module")
def dia10():
    return hrica.load_robot("dia10_left")


def sphere_near_wrist(state, gap, radius=0.05):
    cap = state.capsules()[-1]
    mid = 0.5 * (cap.a + cap.b)
    return Obstacle.from_shape(
        coal.Sphere(radius),
        pin.SE3(np.eye(3), mid + np.array([0.0, 0.0, cap.radius + gap + radius])),
    )


def test_potential_matches_the_paper_formula_and_vanishes_outside():
    eta = np.array([0.1, 0.3, 0.6, 0.9])
    u = potential(eta, 5.0, 0.6)
    expected = np.array([2.5 * (1 / 0.1 - 1 / 0.6) ** 2, 2.5 * (1 / 0.3 - 1 / 0.6) ** 2, 0, 0])
    np.testing.assert_allclose(u, expected, atol=1e-12)
    assert potential(0.6, 5.0, 0.6) == 0.0  # continuous at η_lim


def test_potential_gradient_scale_is_the_derivative_of_the_potential():
    eta = np.linspace(0.05, 0.59, 25)
    h = 1e-7
    fd = (potential(eta + h, 5.0, 0.6) - potential(eta - h, 5.0, 0.6)) / (2 * h)
    np.testing.assert_allclose(potential_gradient_scale(eta, 5.0, 0.6), fd, rtol=1e-6)
    assert potential_gradient_scale(0.7, 5.0, 0.6) == 0.0
    assert np.all(potential_gradient_scale(eta, 5.0, 0.6) <= 0.0)


def test_potential_rejects_non_positive_distances():
    with pytest.raises(hrica.InvalidParameterError, match="η_min"):
        potential(0.0, 5.0, 0.6)
    with pytest.raises(hrica.InvalidParameterError, match="k"):
        potential_gradient_scale(0.1, -1.0, 0.6)


def test_sigma_is_the_configuration_gradient_of_the_total_potential(dia10):
    state = hrica.RobotState(dia10)
    obstacles = [sphere_near_wrist(state, 0.2)]
    field = LinkPotentialField(warm_start=False)
    q = state.q.copy()
    res = field.compute(state, obstacles)
    assert np.linalg.norm(res.sigma) > 0
    h = 1e-6
    fd = np.zeros(dia10.nv)
    for j in range(dia10.nv):
        e = np.zeros(dia10.nv)
        e[j] = h
        state.update(pin.integrate(dia10.model, q, e))
        up = field.compute(state, obstacles).potentials.sum()
        state.update(pin.integrate(dia10.model, q, -e))
        um = field.compute(state, obstacles).potentials.sum()
        fd[j] = (up - um) / (2 * h)
    np.testing.assert_allclose(res.sigma, fd, rtol=1e-5, atol=1e-6)


def test_paper_negative_alpha_null_space_step_increases_the_distance(dia10):
    state = hrica.RobotState(dia10)
    obstacles = [sphere_near_wrist(state, 0.15)]
    field = LinkPotentialField()
    res = field.compute(state, obstacles)
    d0 = res.distances.min_distance
    J = state.jacobian()
    w_inv = np.ones(dia10.nv)  # W = I at mid-range; any positive W keeps the sign
    Jw = w_inv[:, None] * J.T @ np.linalg.inv(J @ (w_inv[:, None] * J.T))
    null = np.eye(dia10.nv) - Jw @ J
    alpha = -1e-2
    u = alpha * null @ (w_inv * res.sigma)
    assert np.linalg.norm(u) > 0
    q1 = pin.integrate(dia10.model, state.q, u * 1e-4 / np.linalg.norm(u))
    state.update(q1)
    assert field.compute(state, obstacles).distances.min_distance > d0
    # and the step does not move the end effector to first order
    np.testing.assert_allclose(J @ u, 0.0, atol=1e-8 * np.linalg.norm(u))


def test_saturation_keeps_the_largest_repulsion_and_stays_finite(dia10):
    state = hrica.RobotState(dia10)
    cap = state.capsules()[-1]
    inside = Obstacle.from_shape(coal.Sphere(0.1), pin.SE3(np.eye(3), 0.5 * (cap.a + cap.b)))
    field = LinkPotentialField(eta_min=0.02)
    res = field.compute(state, [inside])
    assert res.any_contact and res.saturated.any()
    assert np.all(np.isfinite(res.sigma)) and np.all(np.isfinite(res.potentials))
    sat = res.saturated
    np.testing.assert_allclose(res.eta[sat], 0.02)
    np.testing.assert_allclose(res.scales[sat], potential_gradient_scale(0.02, 5.0, 0.6))
    assert np.all(res.scales[res.distances.within] >= potential_gradient_scale(0.02, 5.0, 0.6))


def test_empty_obstacle_list_gives_zero_sigma(dia10):
    res = LinkPotentialField().compute(hrica.RobotState(dia10), [])
    np.testing.assert_array_equal(res.sigma, np.zeros(dia10.nv))
    assert res.link_contributions.shape == (len(res.distances.links), dia10.nv)


def test_per_link_contributions_sum_to_sigma_and_forces_are_minus_gradients(dia10):
    state = hrica.RobotState(dia10)
    obstacles = [sphere_near_wrist(state, 0.1), sphere_near_wrist(state, 0.3, radius=0.1)]
    res = LinkPotentialField().compute(state, obstacles)
    np.testing.assert_allclose(res.link_contributions.sum(axis=0), res.sigma)
    np.testing.assert_allclose(res.forces, -res.gradients)
    expected = res.scales[:, :, None] * res.distances.gradients
    np.testing.assert_allclose(res.gradients, expected)


def test_field_parameters_are_validated():
    with pytest.raises(hrica.InvalidParameterError, match="eta_min"):
        LinkPotentialField(eta_min=0.7, eta_lim=0.6)
    with pytest.raises(hrica.InvalidParameterError, match="distance"):
        LinkPotentialField(distance="voxels")


def test_field_terms_of_every_pair_match_the_array_formulas(dia10):
    """The per-pair loop of from_distances equals potential()/potential_gradient_scale()."""
    state = hrica.RobotState(dia10)
    obstacles = [sphere_near_wrist(state, g, radius=r) for g, r in ((0.01, 0.05), (0.2, 0.1))]
    obstacles.append(Obstacle.from_shape(coal.Sphere(0.1), pin.SE3(np.eye(3), np.full(3, 5.0))))
    field = LinkPotentialField(eta_min=0.02)
    res = field.compute(state, obstacles)
    inside = res.distances.within
    assert inside.sum() >= 2 and (~inside).any()
    eta = np.maximum(res.distances.distances[inside], 0.02)
    np.testing.assert_array_equal(res.eta[inside], eta)
    np.testing.assert_allclose(res.potentials[inside], potential(eta, 5.0, 0.6), rtol=1e-14)
    np.testing.assert_allclose(
        res.scales[inside], potential_gradient_scale(eta, 5.0, 0.6), rtol=1e-14
    )
    np.testing.assert_array_equal(res.eta[~inside], 0.6)
    assert not res.potentials[~inside].any() and not res.scales[~inside].any()


def test_a_non_finite_distance_in_range_is_rejected_not_saturated(dia10):
    state = hrica.RobotState(dia10)
    dist = LinkPotentialField().compute(state, [sphere_near_wrist(state, 0.1)]).distances
    for bad in (np.nan, np.inf):
        d = dist.distances.copy()
        d[dist.within] = bad
        with pytest.raises(hrica.InvalidParameterError, match="finite"):
            LinkPotentialField().from_distances(dist._replace(distances=d))
