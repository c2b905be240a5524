"""The directional SSM command: limit only the motion toward obstacles, and obstacle kinds.

Checks: the QP against an independent formulation solved by two proven QP solvers
(ProxSuite and DAQP), S ≥ S_p (or a retreat) for every pair at
the command actually returned (recomputed here from the distances and an independent link-speed
bound), u = ū when nothing constrains, a retreat that survives where uniform scaling stops, and
that a static table no longer slows the arm where a person at the same distance does.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import nnls

import hrica
from hrica.avoidance import LinkDistanceCalculator
from hrica.obstacles import Obstacle
from hrica.safety import SpeedSeparationMonitor
from hrica.safety.ssm import (
    RETREAT_TOLERANCE,
    STOP_TIME_FRACTIONS,
    SSMParameters,
    project_command,
)

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


# ---------------------------------------------------------------- the QP itself
def _reference_qp(u_bar, A, b, lo, hi):
    """An independent solution of min ½‖u − ū‖² s.t. A u ≤ b, lo ≤ u ≤ hi from two proven
    QP solvers (ProxSuite's dense proxQP and DAQP, through qpsolvers), which must agree.

    Both are checked feasible here; the optimum is unique (strictly convex objective), so two
    independent methods that agree pin it down: proxQP (augmented Lagrangian, solved to 1e-11)
    agrees with DAQP (dual active set, exact to round-off) to ≈ 1e-6 on these instances, and
    DAQP's point is returned.
    """
    from qpsolvers import solve_qp

    n = len(u_bar)
    G, h = (A, b) if len(A) else (None, None)
    sols = []
    for solver, opts in (
        ("proxqp", {"eps_abs": 1e-11, "eps_rel": 0.0}),
        ("daqp", {}),
    ):
        x = solve_qp(np.eye(n), -u_bar, G, h, lb=lo, ub=hi, solver=solver, **opts)
        assert x is not None, f"{solver} found no solution"
        assert np.all(A @ x <= b + 1e-8) and np.all(x <= hi + 1e-8) and np.all(x >= lo - 1e-8)
        sols.append(x)
    np.testing.assert_allclose(sols[0], sols[1], atol=1e-5)
    return sols[1]


def _kkt_residual(u_bar, u, A, b, lo, hi, tol=1e-9):
    """‖(ū − u) − Σ μ_i c_i‖ over the rows active at u, minimised over μ ≥ 0 (NNLS).

    For this convex QP a feasible u with a zero residual is the optimum (KKT sufficiency);
    the residual of a non-optimal u is positive.
    """
    n = len(u)
    C = np.vstack((A, np.eye(n), -np.eye(n)))
    d = np.concatenate((b, hi, -lo))
    assert np.all(C @ u <= d + tol)  # feasible
    active = C @ u >= d - tol
    if not active.any():
        return float(np.linalg.norm(u_bar - u))
    _, res = nnls(C[active].T, u_bar - u)
    return float(res)


def test_projection_matches_an_independent_solver_on_random_instances():
    rng = np.random.default_rng(7)
    for _ in range(60):
        n = 8
        m = int(rng.integers(0, 12))
        u_bar = rng.normal(0, 2.0, n)
        A = rng.normal(size=(m, n))
        b = rng.uniform(0, 1.0, m) * (rng.uniform(size=m) < 0.7)  # some rows b = 0
        hi = rng.uniform(0.2, 3.0, n)
        lo = -hi
        u = project_command(u_bar, A, b, lo, hi)
        ref = _reference_qp(u_bar, A, b, lo, hi)
        assert np.all(A @ u <= b + 1e-9) and np.all(u <= hi + 1e-12) and np.all(u >= lo - 1e-12)
        # optimal: never farther than the reference, and the optimum is unique (strictly convex)
        assert np.linalg.norm(u - u_bar) <= np.linalg.norm(ref - u_bar) + 1e-7
        np.testing.assert_allclose(u, ref, atol=1e-7)
        assert _kkt_residual(u_bar, u, A, b, lo, hi) < 1e-9


def test_projection_of_a_two_dimensional_case_equals_the_brute_force_grid_minimum():
    u_bar = np.array([1.0, 0.2])
    A = np.array([[1.0, 1.0], [1.0, -2.0]])
    b = np.array([0.5, 0.1])
    lo, hi = np.array([-1.0, -0.3]), np.array([1.0, 1.0])
    u = project_command(u_bar, A, b, lo, hi)
    g = np.stack(np.meshgrid(np.linspace(-1, 1, 801), np.linspace(-0.3, 1, 521)), -1).reshape(-1, 2)
    g = g[np.all(g @ A.T <= b + 1e-12, axis=1)]
    best = g[np.argmin(np.linalg.norm(g - u_bar, axis=1))]
    np.testing.assert_allclose(u, best, atol=4e-3)  # grid spacing 2.5 mm
    assert np.linalg.norm(u - u_bar) <= np.linalg.norm(best - u_bar) + 1e-12


def test_projection_returns_u_bar_when_it_is_feasible_and_refuses_empty_or_bad_input():
    u_bar = np.array([0.1, -0.2, 0.3])
    A = np.array([[1.0, 0.0, 0.0]])
    np.testing.assert_allclose(
        project_command(u_bar, A, [1.0], -np.ones(3), np.ones(3)), u_bar, atol=1e-14
    )
    with pytest.raises(hrica.InvalidParameterError, match="empty"):
        project_command(u_bar, A, [-2.0], -np.ones(3), np.ones(3))  # u_0 ≤ −2 and u_0 ≥ −1
    with pytest.raises(hrica.InvalidParameterError, match="shape"):
        project_command(u_bar, np.ones((2, 4)), [0, 0], -np.ones(3), np.ones(3))
    with pytest.raises(hrica.InvalidParameterError, match="lower"):
        project_command(u_bar, A, [1.0], np.ones(3), -np.ones(3))


# ------------------------------------------------------------------- on the arm
@pytest.fixture(scope="module")
def setup(robot):
    return robot, LinkDistanceCalculator(robot), SpeedSeparationMonitor(robot)


def _sphere(centre, radius=0.08, **kw):
    return Obstacle.from_shape(coal.Sphere(radius), pin.SE3(np.eye(3), np.asarray(centre)), **kw)


def _link_speed_bound(state, robot, link, u):
    """Largest capsule point speed of ``link``: end point velocities from the world-aligned
    joint Jacobian (v + ω × r), plus ‖ω‖ r — re-derived here, independently of the monitor."""
    cap = next(c for c in state.capsules() if c.geometry == link.geometry)
    J = pin.getJointJacobian(robot.model, state.data, link.joint, _LWA)
    v, w = J[:3] @ u, J[3:] @ u
    o = state.data.oMi[link.joint].translation
    ends = [np.linalg.norm(v + np.cross(w, p - o)) for p in (cap.a, cap.b)]
    return max(ends) + np.linalg.norm(w) * cap.radius


def _check_protective(state, robot, ssm, d, obstacles, u):
    """S ≥ S_p or v_r ≤ 0 for every pair at the returned u, recomputed from scratch."""
    p = ssm.params
    t_s = float(np.max(np.abs(u) / ssm.deceleration))
    for k, obs in enumerate(obstacles):
        v_h, margin = p.obstacle_terms(obs)
        for i, link in enumerate(d.links):
            if d.within[i, k]:
                sep, v_r = d.distances[i, k], float(-d.gradients[i, k] @ u)
            else:
                sep, v_r = d.eta_lim, _link_speed_bound(state, robot, link, u)
            s_p = p.protective_distance(v_r, t_s, v_h, margin)
            assert v_r <= RETREAT_TOLERANCE or sep >= s_p - 1e-12, (i, k, sep, s_p, v_r)


def test_free_pair_speed_bound_is_the_fastest_capsule_point(setup):
    robot, calc, ssm = setup
    state = hrica.RobotState(robot)
    far = _sphere([3.0, -3.0, 0.5], human=True)  # every pair is free
    d = calc.compute(state, [far])
    assert not d.within.any()
    u = np.random.default_rng(3).uniform(-1, 1, robot.nv) * robot.velocity_limit
    r = ssm.compute(state, u, d, [far])
    for i, link in enumerate(d.links):
        assert r.directed_speed[i, 0] == pytest.approx(_link_speed_bound(state, robot, link, r.u))


def test_free_pairs_are_kept_by_a_uniform_scale_of_the_qp_command(setup):
    """A person beyond η_lim (all pairs free) and a fast command: no QP row binds, the link
    speed bounds do. The QP command at T = τ̄ is ū, its scale σ for the free pairs is the
    uniform s*, so it verifies (not a "fallback") and ties with uniform scaling (kept)."""
    robot, calc, ssm = setup
    state = hrica.RobotState(robot)
    far = _sphere([2.0, -2.0, 1.0], human=True)
    d = calc.compute(state, [far])
    assert not d.within.any()
    u_bar = 0.8 * np.random.default_rng(5).uniform(-1, 1, robot.nv) * robot.velocity_limit
    r = ssm.compute(state, u_bar, d, [far])
    uni = ssm.compute_uniform(state, u_bar, d, [far])
    assert r.method == "uniform" and 0.0 < r.scale < 1.0  # verified QP, not "fallback"
    np.testing.assert_allclose(r.u, uni.u, rtol=1e-12)
    _check_protective(state, robot, ssm, d, [far], r.u)


@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    q_seed=st.integers(0, 2**16),
    offset=st.tuples(*[st.floats(-0.45, 0.45)] * 3),
    human=st.sampled_from([True, None]),
    speed=st.floats(0.05, 1.0),
    with_second=st.booleans(),
)
def test_the_directional_command_never_violates_the_protective_distance(
    setup, q_seed, offset, human, speed, with_second
):
    robot, calc, ssm = setup
    rng = np.random.default_rng(q_seed)
    q = pin.integrate(robot.model, robot.q_home, rng.normal(0, 0.3, robot.nv))
    q = np.clip(q, robot.lower, robot.upper)
    state = hrica.RobotState(robot, q)
    caps = [c for c in state.capsules() if c.joint]
    c = caps[int(rng.integers(len(caps)))]
    obstacles = [_sphere((c.a + c.b) / 2 + np.array(offset) + 0.12, human=human)]
    if with_second:
        obstacles.append(Obstacle.from_points(state.ee_position + rng.normal(0, 0.05, (80, 3))))
    d = calc.compute(state, obstacles)
    u_bar = speed * rng.uniform(-1, 1, robot.nv) * robot.velocity_limit
    r = ssm.compute(state, u_bar, d, obstacles)
    assert np.all(np.abs(r.u) <= robot.velocity_limit) or r.method == "nominal"
    if r.method != "nominal":
        _check_protective(state, robot, ssm, d, obstacles, r.u)
        # never farther from ū than uniform scaling, and 'scale' < 1 when limited
        uni = ssm.compute_uniform(state, u_bar, d, obstacles)
        assert np.linalg.norm(r.u - u_bar) <= np.linalg.norm(uni.u - u_bar) + 1e-12
        assert r.scale < 1.0 and r.limited
    else:
        np.testing.assert_array_equal(r.u, u_bar)


def test_the_command_is_u_bar_when_nothing_constrains(setup):
    robot, calc, ssm = setup
    state = hrica.RobotState(robot)
    u_bar = np.random.default_rng(0).uniform(-1, 1, robot.nv) * robot.velocity_limit
    far_person = _sphere([3.0, 3.0, 0.5], human=True)
    near_table = _sphere(state.ee_position + np.array([0.0, 0.0, -0.3]))  # a fixture 0.3 m below
    # a person beyond η_lim still bounds the link speeds (checked at S = η_lim): go slowly
    for obstacles, speed in (([], 1.0), ([far_person], 0.1), ([near_table], 0.3)):
        d = calc.compute(state, obstacles)
        assert ssm.compute_uniform(state, speed * u_bar, d, obstacles).scale == 1.0
        r = ssm.compute(state, speed * u_bar, d, obstacles)
        assert r.method == "nominal" and r.scale == 1.0 and not r.limited
        np.testing.assert_array_equal(r.u, speed * u_bar)


def _closest_pair(state, calc, obstacle):
    d = calc.compute(state, [obstacle])
    i = int(np.argmin(np.where(d.within, d.distances, np.inf)[:, 0]))
    return d, i, d.gradients[i, 0]


def test_a_retreating_null_space_motion_survives_where_uniform_scaling_stops(setup):
    robot, calc, ssm = setup
    state = hrica.RobotState(robot)
    caps = [c for c in state.capsules() if c.joint]
    elbow = caps[len(caps) // 2]
    person = _sphere((elbow.a + elbow.b) / 2 + np.array([0.0, -0.25, 0.0]), human=True)
    d, i, g = _closest_pair(state, calc, person)
    assert d.distances[i, 0] < ssm.params.protective_distance(0.0, 0.0)  # inside S_p at rest
    J = state.jacobian()
    N = np.eye(robot.nv) - np.linalg.pinv(J) @ J  # motions that leave the tool still
    retreat = N @ g  # ∇ηᵀ N ∇η > 0: the link moves away, the tool does not move
    retreat *= 0.5 / np.abs(retreat / robot.velocity_limit).max()
    approach = -0.3 * robot.velocity_limit.min() * g / np.linalg.norm(g)
    u_bar = retreat + approach
    assert -g @ u_bar > 0  # the nominal command as a whole approaches the person
    uniform = ssm.compute_uniform(state, u_bar, d, [person])
    assert uniform.scale == 0.0 and not uniform.u.any()  # the whole arm stops
    r = ssm.compute(state, u_bar, d, [person])
    assert r.method == "directional"
    assert -g @ r.u <= RETREAT_TOLERANCE  # no approach any more
    assert r.u @ retreat > 0.5 * retreat @ retreat  # most of the retreat is kept
    _check_protective(state, robot, ssm, d, [person], r.u)


def _qp_of(ssm, d, obstacles, u_bar, t_bound):
    """The QP of the module docstring for the stop-time bound T, built here from the S_p
    formula: rows −∇ηᵀ u ≤ v_a(T), |u_i| ≤ min(θ̇_max,i, a_i T)."""
    p = ssm.params
    rows, rhs = [], []
    for k, obs in enumerate(obstacles):
        v_h, margin = p.obstacle_terms(obs)
        s_p0 = p.protective_distance(0.0, t_bound, v_h, margin)  # S_p is affine in v_r
        for i in range(len(d.links)):
            rows.append(-d.gradients[i, k])
            rhs.append(max((d.distances[i, k] - s_p0) / (p.reaction_time + t_bound / 2), 0.0))
    cap = np.minimum(ssm.robot.velocity_limit, ssm.deceleration * t_bound)
    return np.array(rows), np.array(rhs), -cap, cap


def test_directional_command_is_the_qp_optimum_of_an_independent_formulation(robot):
    """All pairs within η_lim (η_lim = 5 m: no free pair): the monitor's command is the optimum
    of the QP built here for the stop-time bound T = f τ̄ (f in STOP_TIME_FRACTIONS) whose
    optimum is closest to ū."""
    calc = LinkDistanceCalculator(robot, eta_lim=5.0)
    ssm = SpeedSeparationMonitor(robot)
    rng = np.random.default_rng(11)
    checked = 0
    for _ in range(12):
        state = hrica.RobotState(robot)
        caps = [c for c in state.capsules() if c.joint]
        c = caps[int(rng.integers(len(caps)))]
        obstacles = [
            _sphere((c.a + c.b) / 2 + rng.uniform(-0.3, 0.3, 3) + [0, -0.35, 0], human=True),
            _sphere(state.ee_position + rng.uniform(-0.3, 0.3, 3) + [0.4, 0, 0], human=True),
        ]
        d = calc.compute(state, obstacles)
        assert d.within.all()
        u_bar = rng.uniform(-0.6, 0.6, robot.nv) * robot.velocity_limit
        r = ssm.compute(state, u_bar, d, obstacles)
        if r.method != "directional":
            continue
        tau = float(np.max(np.abs(u_bar) / ssm.deceleration))
        qps = [_qp_of(ssm, d, obstacles, u_bar, f * tau) for f in STOP_TIME_FRACTIONS]
        dist = [np.linalg.norm(project_command(u_bar, *qp) - u_bar) for qp in qps]
        qp = qps[int(np.argmin(dist))]
        assert _kkt_residual(u_bar, r.u, *qp) < 1e-6  # optimal (KKT certificate)
        ref = _reference_qp(u_bar, *qp)
        np.testing.assert_allclose(r.u, ref, atol=1e-7)
        checked += 1
    assert checked >= 6


# --------------------------------------------------------------- obstacle kinds
def test_a_static_table_does_not_slow_the_arm_where_a_person_at_the_same_distance_does(setup):
    robot, calc, ssm = setup
    state = hrica.RobotState(robot)
    below = state.ee_position - np.array([0.0, 0.0, 0.30])
    M = pin.SE3(np.eye(3), below)
    table = Obstacle.from_shape(coal.Box(0.6, 0.6, 0.1), M, label="table")
    person = Obstacle.from_shape(coal.Box(0.6, 0.6, 0.1), M, label="person", human=True)
    assert not table.is_human and person.is_human
    d, i, g = _closest_pair(state, calc, table)
    assert d.distances[i, 0] < 0.3  # well inside S_p of a person at rest (≈ 0.33 m)
    u_bar = -0.4 * g / np.linalg.norm(g)  # straight toward it
    u_bar *= min(1.0, 0.5 / np.abs(u_bar / robot.velocity_limit).max())
    on_table = ssm.compute(state, u_bar, d, [table])
    near_person = ssm.compute(state, u_bar, d, [person])
    assert on_table.method == "nominal" and on_table.scale == 1.0
    np.testing.assert_array_equal(on_table.u, u_bar)
    assert near_person.limited and -g @ near_person.u <= RETREAT_TOLERANCE
    # the table's S_p has only Z_r and the robot's own terms
    v_r = float(-g @ u_bar)
    t_s = on_table.stop_time
    p = ssm.params
    expected = v_r * p.reaction_time + 0.5 * v_r * t_s + p.robot_uncertainty
    assert on_table.protective[i, 0] == pytest.approx(expected)


def test_obstacle_terms_follow_the_kind_of_obstacle():
    p = SSMParameters()
    pts = np.random.default_rng(0).normal(0, 0.05, (50, 3)) + np.array([1.0, 0, 1.0])
    fast = np.array([0.0, 2.0, 0.0])
    sphere = coal.Sphere(0.1)
    assert p.obstacle_terms(_sphere([1, 0, 1])) == (0.0, p.robot_uncertainty)
    assert p.obstacle_terms(Obstacle.from_shape(sphere, velocity=[0.3, 0.4, 0])) == (
        pytest.approx(0.5),
        p.robot_uncertainty,
    )  # a moving fixture: its own speed, no sensing terms
    assert p.obstacle_terms(_sphere([1, 0, 1], human=True)) == (p.human_speed, p.margin)
    assert p.obstacle_terms(Obstacle.from_points(pts)) == (p.human_speed, p.margin)
    assert p.obstacle_terms(Obstacle.from_points(pts, velocity=fast)) == (2.0, p.margin)
    assert p.obstacle_terms(Obstacle.from_points(pts, human=False)) == (0.0, p.margin)
    assert p.obstacle_terms(None) == (p.human_speed, p.margin)


def test_the_human_flag_is_validated_and_defaults_to_the_obstacle_kind():
    pts = np.zeros((3, 3))
    assert Obstacle.from_points(pts).is_human
    assert not Obstacle.from_points(pts, human=False).is_human
    assert not Obstacle.from_shape(coal.Sphere(0.1)).is_human
    assert Obstacle.from_shape(coal.Sphere(0.1), human=np.bool_(True)).human is True
    for bad in ("yes", 1, 0.0):
        with pytest.raises(hrica.InvalidParameterError, match="human must be True"):
            Obstacle.from_shape(coal.Sphere(0.1), human=bad)  # type: ignore[arg-type]


def test_the_method_is_validated(robot):
    with pytest.raises(hrica.InvalidParameterError, match="method"):
        SpeedSeparationMonitor(robot, method="fast")
