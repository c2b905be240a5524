"""Velocity dampers (hrica.safety.EvasionLayer): every returned command satisfies them.

Checks, on random configurations, obstacles (in contact, inside d_s, in range), obstacle
velocities and nominal commands, for several robots of ``hrica.available_robots()``:

* the damper inequality nᵀ(J_p u − v_O) ≥ −ξ (d − d_s)/(d_i − d_s) (and ∇ηᵀu ≥ v_sep below
  d_s), recomputed here from the distances, holds for every command the layer calls optimal;
  when it relaxes, an independent LP (HiGHS) confirms that the damper set is empty;
* a pair in contact or inside d_s never gets closer: Coal's distance after one step
  u Δt on the manifold (``pin.integrate``) is not smaller, to second order;
* the command is the QP optimum (KKT, and an independent active-set solver agrees); an empty
  damper set gives the least-relaxed command;
* the command equals ū when no constraint binds (the task yields only as far as required);
* self-collision and fixture pairs are dampers too.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.optimize import linprog

import hrica
from hrica.avoidance import LinkDistanceCalculator
from hrica.exceptions import InvalidParameterError
from hrica.obstacles import Obstacle
from hrica.safety import EvasionLayer, EvasionParameters
from hrica.safety.qp import project_weighted
from hrica.state import RobotState

_TOL = 1e-7  # [m/s]: DAQP's primal tolerance on the rows, far below any physical speed
_ROBOTS = ("dia10_left", "panda", "ur5")


def _scene(robot, seed: int, n_obs: int):
    """A random configuration, obstacles near random link points, velocities and ū."""
    rng = np.random.default_rng(seed)
    q = robot.random_configuration(rng, margin=0.05)
    state = RobotState(robot, q)
    caps = [c for c in state.capsules() if c.joint > 0]
    obstacles = []
    for k in range(n_obs):
        c = caps[rng.integers(len(caps))]
        p = c.a + rng.uniform() * (c.b - c.a)
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        radius = rng.uniform(0.03, 0.15)
        gap = rng.uniform(-0.04, 0.42)  # contact, inside d_s, in range, beyond d_i
        centre = p + (c.radius + radius + gap) * direction
        v = rng.normal(size=3) * rng.uniform(0.0, 1.6)
        obstacles.append(
            Obstacle.from_shape(
                coal.Sphere(radius),
                pin.SE3(np.eye(3), centre),
                velocity=v,
                label=f"o{k}",
                human=True,
            )
        )
    u_bar = rng.uniform(-1.0, 1.0, robot.nv) * robot.velocity_limit
    return state, obstacles, u_bar


@pytest.fixture(scope="module")
def layers():
    out = {}
    for name in _ROBOTS:
        robot = hrica.load_robot(name)
        out[name] = (robot, EvasionLayer(robot))
    return out


def _damper_rows(layer: EvasionLayer, state, obstacles):
    """The obstacle dampers re-derived from the distances: (∇η, bound, d) per pair < d_i."""
    p = layer.params
    d = LinkDistanceCalculator(layer.robot, p.influence).compute(state, obstacles)
    out = []
    for i, k in zip(*np.nonzero(d.within & (d.distances < p.influence)), strict=True):
        if np.linalg.norm(d.gradients[i, k]) < 1e-6:
            continue  # no joint can change this distance (the layer leaves it out)
        dist = float(d.distances[i, k])
        approach = max(float(d.normals[i, k] @ obstacles[k].velocity), 0.0)
        need = -p.xi * (dist - p.safety) / (p.influence - p.safety) + approach
        if dist < p.safety:
            need = max(need, p.separation_speed)
        out.append((d.gradients[i, k], need, dist, d.links[i], k))
    return out


def _coal_distance(state, link, obstacle) -> float:
    go = state.robot.collision_model.geometryObjects[link.geometry]
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    M = state.geometry_placement(link.geometry)
    return coal.distance(go.geometry, M, obstacle.geometry, obstacle.placement, req, res)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    name=st.sampled_from(_ROBOTS),
    seed=st.integers(0, 2**31 - 1),
    n_obs=st.integers(1, 4),
)
def test_every_returned_command_satisfies_the_dampers(layers, name, seed, n_obs):
    robot, layer = layers[name]
    state, obstacles, u_bar = _scene(robot, seed, n_obs)
    res = layer.compute(state, u_bar, obstacles)
    u = res.u
    assert np.isfinite(u).all()
    lo, hi = layer.box(state.q)
    assert np.all(u >= lo - 1e-12) and np.all(u <= hi + 1e-12)
    assert np.all(np.abs(u) <= robot.velocity_limit + 1e-12)
    rows = _damper_rows(layer, state, obstacles)
    rates = [float(g @ u) for g, *_ in rows]
    # the hard rows: a pair in contact or inside d_s is never approached
    for (_, _, dist, *_), rate in zip(rows, rates, strict=True):
        if dist < layer.params.safety:
            assert rate >= -_TOL
    if res.solution.status == "optimal":
        for (_, need, *_), rate in zip(rows, rates, strict=True):
            assert rate >= need - _TOL
        # the layer's own rows hold as well (self-collision, joints)
        assert np.all(res.rate <= res.rows.b + _TOL)
    elif res.solution.status == "failed":  # DAQP failed even at λ = 1 (≈ 1 in 1000 here)
        assert np.array_equal(u, np.zeros(robot.nv))  # inside every row at λ = 1
    else:
        assert res.solution.status == "relaxed"
        # an independent LP (HiGHS) confirms that the rows and the box have no common point,
        # and that the relaxation is the least (to the bisection's 1/64)
        A, b, bounds = res.rows.A, res.rows.b, list(zip(lo, hi, strict=True))
        assert linprog(np.zeros(robot.nv), A_ub=A, b_ub=b, bounds=bounds).status == 2
        need = np.where(res.rows.soft & (b < 0), -b, 0.0)
        lam = res.solution.relaxation
        assert np.all(res.rate <= b + lam * need + _TOL)
        if lam > 0.02:  # the bisection's resolution: 1/64
            less = b + (lam - 0.02) * need
            assert linprog(np.zeros(robot.nv), A_ub=A, b_ub=less, bounds=bounds).status == 2


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(_ROBOTS), seed=st.integers(0, 2**31 - 1))
def test_a_pair_in_contact_never_gets_closer(layers, name, seed):
    robot, layer = layers[name]
    state, obstacles, u_bar = _scene(robot, seed, 3)
    res = layer.compute(state, u_bar, obstacles)
    close = [r for r in _damper_rows(layer, state, obstacles) if r[2] < layer.params.safety]
    dt = 1e-4
    after = RobotState(robot, pin.integrate(robot.model, state.q, res.u * dt))
    for _, _, _, link, k in close:
        before = _coal_distance(state, link, obstacles[k])
        later = _coal_distance(after, link, obstacles[k])
        # first order: ∇ηᵀu dt ≥ 0; the second-order term of a 1e-4 s step is < 1e-7 m
        assert later >= before - 1e-7, (link.name, before, later)


def test_command_is_the_qp_optimum_kkt_and_cross_checked(layers):
    """KKT of the projection at DAQP's point, and the same point from an independent solver:
    the SSM's former NNLS + primal active set, frozen in ``test_safety_ssm_frozen.py``
    (W = I here)."""
    from test_safety_ssm_frozen import _ref_least_distance

    robot, layer = layers["dia10_left"]
    checked = 0
    for seed in range(150):
        if checked >= 12:
            break
        state, obstacles, u_bar = _scene(robot, 1000 + seed, 3)
        res = layer.compute(state, u_bar, obstacles)
        if res.solution.status != "optimal" or not len(res.rows.b):
            continue
        A, b, u = res.rows.A, res.rows.b, res.u
        lo, hi = layer.box(state.q)
        # KKT: W (u − ū) + Aᵀλ + μ_hi − μ_lo = 0, λ, μ ≥ 0 on the active rows
        act = np.abs(A @ u - b) <= 1e-8
        at_hi, at_lo = np.abs(u - hi) <= 1e-10, np.abs(u - lo) <= 1e-10
        G = np.vstack([A[act], np.eye(robot.nv)[at_hi], -np.eye(robot.nv)[at_lo]])
        r = -(layer.weights * (u - u_bar))
        if len(G):
            mult, *_ = np.linalg.lstsq(G.T, r, rcond=None)
            assert np.all(mult >= -1e-6)
            assert np.allclose(G.T @ mult, r, atol=1e-6)
        else:
            assert np.allclose(u, u_bar)
        other = _ref_least_distance(u_bar, A, b, lo, hi)
        assert other is not None
        np.testing.assert_allclose(other, u, rtol=0, atol=1e-9)
        checked += 1
    assert checked >= 10


def test_an_empty_damper_set_gives_the_least_relaxed_command():
    """Two dampers on one joint that cannot both hold (u0 ≥ 1 and u0 ≤ −1: two people on both
    sides of a link): both demanded speeds relax by the same fraction, to u0 = 0 (λ* = 1 to
    1/64) while a hard row (u1 ≥ 0) holds; and a demanded retreat u0 ≥ 1 against a hard
    u0 ≤ 0.5 relaxes to exactly the boundary, λ* = 0.5."""
    n = 2
    box = (-2 * np.ones(n), 2 * np.ones(n))
    A = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0]])
    b = np.array([-1.0, -1.0, 0.0])  # u0 ≥ 1, u0 ≤ −1 (soft), u1 ≥ 0 (hard)
    soft = np.array([True, True, False])
    sol = project_weighted(np.array([0.3, -0.5]), np.ones(n), A, b, *box, soft)
    assert sol.status == "relaxed"
    assert sol.relaxation == pytest.approx(1.0, abs=1 / 64)
    assert abs(sol.u[0]) < 1 / 64
    assert sol.u[1] >= -1e-12  # the hard row holds
    # u0 ≥ 1 (soft) against u0 ≤ 0.5 (hard): feasible once 1 (1 − λ) ≤ 0.5, λ* = 0.5
    A = np.array([[-1.0, 0.0], [1.0, 0.0]])
    b = np.array([-1.0, 0.5])
    sol = project_weighted(np.zeros(n), np.ones(n), A, b, *box, np.array([True, False]))
    assert sol.status == "relaxed"
    assert sol.relaxation == pytest.approx(0.5, abs=1 / 64)
    assert sol.u[0] == pytest.approx(0.5, abs=1 / 64)
    assert sol.u[0] <= 0.5 + 1e-12


def test_a_relaxed_solution_reports_its_rows_active_at_the_relaxed_bound():
    """``QPSolution.active`` of a relaxed solution names the rows at the bound the QP enforced,
    b_λ = b + λ* max(−b, 0) on the soft rows (``QPSolution.bound``), not at the unreachable b:
    u0 ≥ 1 (soft) against u0 ≤ 0.5 (hard) ends at u0 = 0.5 with both rows binding; two
    opposite retreats on one joint end at u0 = 0 with both relaxed rows at 0."""
    n = 2
    box = (-2 * np.ones(n), 2 * np.ones(n))
    A = np.array([[-1.0, 0.0], [1.0, 0.0]])
    b = np.array([-1.0, 0.5])
    soft = np.array([True, False])
    sol = project_weighted(np.zeros(n), np.ones(n), A, b, *box, soft)
    assert sol.status == "relaxed" and 0 < sol.relaxation < 1
    want_bound = np.where(soft, b + sol.relaxation * np.maximum(-b, 0.0), b)
    np.testing.assert_array_equal(sol.bound, want_bound)
    np.testing.assert_array_equal(sol.active, np.abs(A @ sol.u - want_bound) <= 1e-9)
    assert sol.active.tolist() == [True, True]  # u0 = 1 − λ* = 0.5 presses on both rows
    np.testing.assert_allclose(sol.slack, [1.0 - sol.u[0], 0.0], atol=1e-12)  # as given
    A = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0]])
    b = np.array([-1.0, -1.0, 0.0])  # u0 ≥ 1, u0 ≤ −1 (soft), u1 ≥ 0 (hard)
    sol = project_weighted(np.array([0.3, -0.5]), np.ones(n), A, b, *box, np.array([1, 1, 0], bool))
    assert sol.status == "relaxed" and sol.relaxation == 1.0
    np.testing.assert_array_equal(sol.bound, [0.0, 0.0, 0.0])
    assert sol.active.tolist() == [True, True, True]
    # an optimal solution: the bound is b itself
    sol = project_weighted(np.array([0.3, 0.5]), np.ones(n), A[2:], b[2:], *box)
    assert sol.status == "optimal" and sol.bound is not None
    np.testing.assert_array_equal(sol.bound, b[2:])
    assert not sol.active.any()


def test_command_is_nominal_when_nothing_binds(layers):
    robot, layer = layers["dia10_left"]
    state = RobotState(robot, robot.q_home)
    far = Obstacle.from_shape(coal.Sphere(0.1), pin.SE3(np.eye(3), np.array([3.0, 0, 1.0])))
    u_bar = 0.1 * robot.velocity_limit * np.linspace(-1, 1, robot.nv)
    res = layer.compute(state, u_bar, [far])
    assert res.solution.status == "optimal"
    assert np.array_equal(res.u, u_bar) or np.allclose(res.u, u_bar, atol=1e-12)
    assert res.deviation < 1e-12


def test_a_person_walking_at_a_still_link_drives_it_away(layers):
    """Above d_s a still person only caps the approach; one walking at the link at 1 m/s
    makes the damper bound negative: ∇ηᵀu ≥ 1 m/s − ξ (d − d_s)/(d_i − d_s) > 0."""
    robot, layer = layers["dia10_left"]
    state = RobotState(robot, robot.q_home)
    cap = next(c for c in state.capsules() if c.name == "left_link_b_0")
    p = 0.5 * (cap.a + cap.b)
    n = np.array([1.0, 0.0, 0.0])
    centre = p + n * (cap.radius + 0.1 + 0.25)
    still = Obstacle.from_shape(coal.Sphere(0.1), pin.SE3(np.eye(3), centre), human=True)
    walking = Obstacle.from_shape(
        coal.Sphere(0.1), pin.SE3(np.eye(3), centre), velocity=-n, human=True
    )
    u0 = np.zeros(robot.nv)
    assert np.allclose(layer.compute(state, u0, [still]).u, 0.0)
    res = layer.compute(state, u0, [walking])
    d = LinkDistanceCalculator(robot, 0.4).compute(state, [walking])
    i = [li.name for li in d.links].index("left_link_b_0")
    rate = float(d.gradients[i, 0] @ res.u)
    prm = layer.params
    need = 1.0 - prm.xi * (d.distances[i, 0] - prm.safety) / (prm.influence - prm.safety)
    assert need > 0.3
    assert rate >= need - _TOL


def test_self_collision_pairs_are_dampers(layers):
    robot, layer = layers["dia10_left"]
    rng = np.random.default_rng(3)
    seen = 0
    for _ in range(300):
        q = robot.random_configuration(rng, margin=0.05)
        state = RobotState(robot, q)
        rows, _ = layer.rows(state)
        idx = [k for k, kind in enumerate(rows.kind) if kind == "self"]
        if not idx:
            continue
        u_bar = rng.uniform(-1, 1, robot.nv) * robot.velocity_limit
        res = layer.compute(state, u_bar)
        if res.solution.status == "optimal":
            assert np.all(res.rate[idx] <= rows.b[idx] + _TOL)
        # the rate of a self pair is the finite difference of its capsule distance
        k = idx[0]
        dt = 1e-6
        du = rng.normal(size=robot.nv)
        g = -rows.A[k]
        name_a, name_b = rows.label[k].split("|")

        def dist(qq, name_a=name_a, name_b=name_b):
            s = RobotState(robot, qq)
            caps = {c.name: c for c in s.capsules()}
            a, b = caps[name_a], caps[name_b]
            from hrica.geometry import capsule_distances

            return float(capsule_distances(a.a, a.b, a.radius, b.a, b.b, b.radius))

        fd = (
            dist(pin.integrate(robot.model, q, du * dt))
            - dist(pin.integrate(robot.model, q, -du * dt))
        ) / (2 * dt)
        assert abs(fd - g @ du) <= 1e-5 * (1 + abs(fd))
        seen += 1
        if seen >= 5:
            break
    assert seen >= 3


def test_a_fixture_is_a_damper(layers):
    """A table under the tool: the tool may not be driven down into it faster than the
    fixture damper allows."""
    robot = layers["dia10_left"][0]
    state = RobotState(robot, robot.q_home)
    cap = next(c for c in state.capsules() if c.name == "left_link_b_0")
    low = min(cap.a[2], cap.b[2]) - cap.radius
    top = low - 0.05  # 5 cm below the tool
    table = Obstacle.from_shape(
        coal.Box(0.3, 0.3, 0.2), pin.SE3(np.eye(3), np.array([*cap.a[:2], top - 0.1]))
    )
    layer = EvasionLayer(robot, fixtures=[table])
    rows0, _ = layer.rows(state)
    k0 = [lb.startswith("left_link_b_0|") for lb in rows0.label].index(True)
    a = rows0.A[k0]
    u_bar = 0.5 * a / float(a @ a)  # drives the tool's witness into the table at 0.5 m/s
    res = layer.compute(state, u_bar)
    rows = [
        k for k, (kind, label) in enumerate(zip(res.rows.kind, res.rows.label, strict=True))
        if kind == "fixture" and label.startswith("left_link_b_0|")
    ]  # fmt: skip
    assert rows
    k = rows[0]
    assert res.solution.status == "optimal"
    assert res.rate[k] <= res.rows.b[k] + _TOL
    assert res.rows.A[k] @ u_bar > res.rows.b[k] + 0.1  # ū approached faster than allowed


def test_bad_input_is_refused(layers):
    robot, layer = layers["dia10_left"]
    state = RobotState(robot, robot.q_home)
    with pytest.raises(InvalidParameterError):
        layer.compute(state, np.full(robot.nv, np.nan))
    with pytest.raises(InvalidParameterError):
        layer.compute(state, np.zeros(3))
    with pytest.raises(InvalidParameterError):
        EvasionParameters(safety=0.5, influence=0.4)
    with pytest.raises(InvalidParameterError):
        EvasionParameters(xi=-1.0)
    with pytest.raises(InvalidParameterError):
        EvasionLayer(robot, fixtures=["table"])
    other = hrica.load_robot("panda")
    with pytest.raises(InvalidParameterError):
        layer.compute(RobotState(other, other.q_home), np.zeros(other.nv))


def test_while_stopping_a_link_in_contact_is_never_moved_further_in(layers):
    """A watchdog stop: the stop ramp's command still moves the arm (it decelerates); with
    the evasion layer the links in contact do not approach the person by it, and nothing
    else is demanded (no damper retreat, no joint dampers)."""
    robot, layer = layers["dia10_left"]
    checked = 0
    for seed in range(60):
        state, obstacles, u_bar = _scene(robot, 5000 + seed, 2)
        close = [r for r in _damper_rows(layer, state, obstacles) if r[2] < layer.params.safety]
        if not close:
            continue
        res = layer.compute(state, u_bar, obstacles, stopping=True)
        assert res.solution.status in ("optimal", "failed")
        for g, *_ in close:
            assert float(g @ res.u) >= -_TOL
        assert set(res.rows.kind) <= {"obstacle", "self"}
        assert np.all(res.rows.b == 0.0)
        if not (res.rows.A @ u_bar > 0).any():  # ū approaches none of them: kept as it is
            np.testing.assert_allclose(res.u, np.clip(u_bar, *layer.box(state.q)), atol=1e-9)
        checked += 1
    assert checked >= 10


def test_the_safety_layer_keeps_the_never_closer_rows_during_a_watchdog_stop(layers):
    """The arm moves the wrist up (no person sensed); then a person is in contact above the
    wrist and the watchdog stops the arm (no frame arrives). The stop ramp alone keeps moving
    the wrist up into the person while it decelerates; with the evasion layer it does not."""
    from hrica import AvoidanceController
    from hrica.references.sample import ReferenceSample
    from hrica.safety import PerceptionWatchdog, SafetyLayer

    robot, _ = layers["dia10_left"]
    rates = {}
    for name in ("ramp only", "evade"):
        state = RobotState(robot, robot.q_home)
        ctrl = AvoidanceController(robot)
        ev = EvasionLayer(robot, dt=ctrl.kinematic.dt) if name == "evade" else None
        layer = SafetyLayer(ctrl, evasion=ev)
        up = ReferenceSample(
            state.ee_position + np.array([0.0, 0.0, 0.2]),
            np.zeros(3),
            state.ee_quaternion,
            np.zeros(3),
        )
        for k in range(10):  # moving up
            u = layer.step(state, up, [], 0.002 * k).u
            state.update(pin.integrate(robot.model, state.q, u * 0.002))
        cap = next(c for c in state.capsules() if c.name == "left_link_b_0")
        centre = 0.5 * (cap.a + cap.b) + np.array([0.0, 0.0, cap.radius + 0.05])
        person = Obstacle.from_shape(coal.Sphere(0.1), pin.SE3(np.eye(3), centre), human=True)
        layer.watchdog = PerceptionWatchdog(0.1)  # no frame has arrived: stop
        calc = LinkDistanceCalculator(robot, 0.6)
        worst = np.inf
        for k in range(10, 20):
            safe = layer.step(state, up, [person], 0.002 * k)
            assert safe.scale == 0.0  # stopping
            d = calc.compute(state, [person])
            i = [li.name for li in d.links].index("left_link_b_0")
            assert d.distances[i, 0] < 0  # in contact
            worst = min(worst, float(d.gradients[i, 0] @ safe.u))
            state.update(pin.integrate(robot.model, state.q, safe.u * 0.002))
        rates[name] = worst
    assert rates["ramp only"] < -0.05  # the ramp alone pushes the wrist into the person
    assert rates["evade"] >= -_TOL


@pytest.mark.parametrize("name", hrica.available_robots())
def test_usable_on_its_own_over_the_paper_controller_for_every_robot(name):
    """``EvasionLayer`` over ``AvoidanceController`` on each registered robot: a person
    walking at the tool at 1 m/s, 10 cm away; the command is finite, within the limits,
    and the tool's pair separates as the damper demands."""
    from hrica import AvoidanceController
    from hrica.references.sample import ReferenceSample

    robot = hrica.load_robot(name)
    state = RobotState(robot, robot.q_home)
    ctrl = AvoidanceController(robot)
    layer = EvasionLayer(robot, dt=ctrl.kinematic.dt)
    tool = state.ee_position
    outward = np.append(tool[:2] / np.linalg.norm(tool[:2]), 0.0)
    centre = tool + outward * 0.3
    person = Obstacle.from_shape(
        coal.Sphere(0.12), pin.SE3(np.eye(3), centre), velocity=-outward, human=True
    )
    ref = ReferenceSample(tool, np.zeros(3), state.ee_quaternion, np.zeros(3))
    step = ctrl.step(state, ref, [person])
    res = layer.compute(state, step.u, [person], step.field.distances)
    assert np.isfinite(res.u).all()
    assert np.all(np.abs(res.u) <= robot.velocity_limit + 1e-12)
    assert res.solution.status in ("optimal", "relaxed")
    for g, need, *_ in _damper_rows(layer, state, [person]):
        if res.solution.status == "optimal":
            assert float(g @ res.u) >= need - _TOL
    assert any(k == "obstacle" for k in res.rows.kind)


def test_the_bench_rows_report_cycles_qp_and_constraint_counts():
    import json

    from hrica.bench.avoidance import _person_positions, _trajectory, human_cloud
    from hrica.bench.evasion import format_evasion_rows, run_evasion_bench

    robot = hrica.load_robot("dia10_left")
    cloud = human_cloud(3000, _person_positions(1)[0], np.random.default_rng(0))
    r = run_evasion_bench(_trajectory(robot, 4), [cloud], rounds=2)
    for v in ("paper", "ssm", "evade"):
        assert r[v]["median_us"] > 0 and r[v]["n"] == 4
        assert 0 < r[v]["cpu_median_us"]
    assert r["ratio_evade_over_paper"] == pytest.approx(
        r["evade"]["median_us"] / r["paper"]["median_us"]
    )
    for which in ("cloud", "capsules"):
        q = r["qp"][which]
        assert q["constraints"]["problems"] == 4 and q["constraints"]["box"] == robot.nv
        assert q["daqp"]["max_diff_vs_daqp"] == 0.0
        assert q["ssm_project_command"]["max_diff_vs_daqp"] < 1e-6
    assert r["qp"]["capsules"]["constraints"]["median"] > r["qp"]["cloud"]["constraints"]["median"]
    assert r["evade"]["constraints_median"] == r["qp"]["cloud"]["constraints"]["median"]
    assert r["evade"]["constraints_max"] == r["qp"]["cloud"]["constraints"]["max"]
    json.dumps(r)
    lines = format_evasion_rows(r)
    assert any("targets:" in line for line in lines)
    evade_row = next(line for line in lines if line.strip().startswith("evade "))
    assert f"{r['evade']['constraints_max']} max) + box" in evade_row  # the constraint count
