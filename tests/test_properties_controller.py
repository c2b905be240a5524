"""Property tests: for any finite input the command is finite and within the limits."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import hrica
from hrica import AvoidanceController
from hrica.control import KinematicController
from hrica.obstacles import Obstacle
from hrica.references import ReferenceSample
from hrica.safety import SafetyLayer, SpeedSeparationMonitor

ROBOT = hrica.load_robot("dia10_left")
N = ROBOT.nq
SETTINGS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True
)
finite = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
unit = st.floats(-1.0, 1.0, allow_nan=False)


@st.composite
def configurations(draw):
    """Inside the limits, or up to 0.2 rad beyond them."""
    f = draw(arrays(np.float64, N, elements=st.floats(-0.1, 1.1)))
    return ROBOT.lower + f * (ROBOT.upper - ROBOT.lower)


@st.composite
def references(draw):
    p = draw(arrays(np.float64, 3, elements=st.floats(-3.0, 3.0)))
    v = draw(arrays(np.float64, 3, elements=st.floats(-5.0, 5.0)))
    w = draw(arrays(np.float64, 3, elements=st.floats(-5.0, 5.0)))
    q = draw(arrays(np.float64, 4, elements=unit).filter(lambda x: np.linalg.norm(x) > 0.1))
    return ReferenceSample(p, v, q / np.linalg.norm(q), w)


@st.composite
def spheres_near_the_arm(draw, state):
    """0–3 spheres placed within 0.5 m of random points of the arm's capsules."""
    caps = [c for c in state.capsules() if c.joint > 0]
    out = []
    for _ in range(draw(st.integers(0, 3))):
        c = caps[draw(st.integers(0, len(caps) - 1))]
        s = draw(st.floats(0.0, 1.0))
        off = draw(arrays(np.float64, 3, elements=st.floats(-0.5, 0.5)))
        r = draw(st.floats(0.02, 0.3))
        centre = c.a + s * (c.b - c.a) + off
        vel = draw(arrays(np.float64, 3, elements=st.floats(-2.0, 2.0)))
        out.append(Obstacle.from_shape(coal.Sphere(r), pin.SE3(np.eye(3), centre), velocity=vel))
    return out


def _within_limits(u: np.ndarray) -> bool:
    return bool(np.isfinite(u).all() and np.all(np.abs(u) <= ROBOT.velocity_limit * (1 + 1e-12)))


@SETTINGS
@given(
    q=configurations(),
    ref=references(),
    kp=st.floats(1e-3, 1e4),
    ko=st.floats(1e-3, 1e4),
    alpha=st.floats(-10.0, 10.0),
)
def test_kinematic_command_is_finite_and_within_velocity_limits(q, ref, kp, ko, alpha):
    state = hrica.RobotState(ROBOT, q)
    res = KinematicController(ROBOT, kp=kp, ko=ko, alpha=alpha).step(state, ref)
    assert _within_limits(res.u)
    outside_hi, outside_lo = q > ROBOT.upper, q < ROBOT.lower
    assert np.all(res.u[outside_hi] <= 0.0) and np.all(res.u[outside_lo] >= 0.0)


@SETTINGS
@given(data=st.data(), q=configurations(), ref=references(), k=st.floats(1e-3, 1e3))
def test_avoidance_command_is_finite_and_within_limits_for_spheres_near_the_arm(data, q, ref, k):
    state = hrica.RobotState(ROBOT, q)
    obstacles = data.draw(spheres_near_the_arm(state))
    step = AvoidanceController(ROBOT, k=k).step(state, ref, obstacles)
    assert _within_limits(step.u)
    assert np.isfinite(step.control.u_task).all()


@SETTINGS
@given(data=st.data(), q=configurations(), ref=references())
def test_safety_layer_command_is_finite_within_limits_and_never_faster_than_ssm(data, q, ref):
    state = hrica.RobotState(ROBOT, q)
    obstacles = data.draw(spheres_near_the_arm(state))
    ssm = SpeedSeparationMonitor(ROBOT)
    layer = SafetyLayer(AvoidanceController(ROBOT), ssm=ssm)
    layer.ramp.reset(data.draw(arrays(np.float64, N, elements=st.floats(-1.0, 1.0))))
    safe = layer.step(state, ref, obstacles, 0.0)
    assert _within_limits(safe.u)
    if safe.ssm is not None:
        assert 0.0 <= safe.ssm.scale <= 1.0
        assert np.isfinite(safe.ssm.protective).all()


@SETTINGS
@given(
    u=arrays(np.float64, N, elements=finite),
    q=configurations(),
)
def test_limit_command_output_is_within_velocity_limits_for_any_finite_u(u, q):
    from hrica.control import limit_command

    out = limit_command(u, q, ROBOT.lower, ROBOT.upper, ROBOT.velocity_limit, 1 / 500, 0.01)
    assert _within_limits(out.u)


@pytest.mark.parametrize("seed", range(6))
def test_ssm_scale_makes_the_critical_separation_equal_to_the_protective_distance(seed):
    """Cross-check of the quadratic: at s* the constrained pair has S = S_p exactly."""
    rng = np.random.default_rng(seed)
    state = hrica.RobotState(ROBOT)
    ctrl = AvoidanceController(ROBOT)
    ssm = SpeedSeparationMonitor(ROBOT)
    p = state.ee_position
    obs = Obstacle.from_shape(
        coal.Sphere(0.05), pin.SE3(np.eye(3), p + np.array([0.6, 0.0, 0.0])), human=True
    )  # a person's head: the human terms of S_p apply
    d = ctrl.field.compute(state, [obs]).distances
    g = d.gradients[np.argmin(np.where(d.within, d.distances, np.inf)), 0]
    u = -3.0 * g / np.linalg.norm(g) + rng.uniform(-0.3, 0.3, N)  # toward the sphere
    res = ssm.compute_uniform(state, u, d, [obs])  # the quadratic in s (the safe fallback)
    assert 0.0 <= res.scale < 1.0
    tau = np.max(np.abs(u) / ssm.deceleration)
    checked = 0
    for i, k in np.argwhere(d.within & np.isfinite(res.allowed) & (res.allowed > 0)):
        s_ik = res.allowed[i, k]
        v_r = -(d.gradients[i, k] @ u)  # independent re-derivation with the scalar formula
        sp = ssm.params.protective_distance(s_ik * v_r, s_ik * tau)
        assert sp == pytest.approx(d.distances[i, k], abs=1e-9)
        assert ssm.params.protective_distance(1.01 * s_ik * v_r, 1.01 * s_ik * tau) > sp
        checked += 1
    assert checked > 0
    assert res.scale <= res.allowed.min() + 1e-15
