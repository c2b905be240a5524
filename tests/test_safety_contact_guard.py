"""The contact guard of the ``ssm`` and ``evade`` profiles (step 4d of
:mod:`hrica.safety.layer`): no command of a ramped cycle (a stop, the resume after it, a failed
controller) reduces the distance of a pair in contact or inside d_s by the robot's own motion.

* the soak scenario that found it (sweep seed 424242, ssm, people at 1.0–1.6 m/s, scenario 51,
  shortened to 1 s: the person walks into the arm at 1.22 m/s, an intrusion stop ramps a
  retreat into an approach on stale obstacles — 14 robot-approach cycles before the guard);
* random scenes on seeds not used anywhere else: a stop of a failed controller from a random
  command, checked by Coal after ``pin.integrate``; and the hold on stale obstacles or
  unmeasurable distances.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest
from test_safety_evasion import _coal_distance, _scene

import hrica
from hrica.avoidance import LinkDistanceCalculator
from hrica.control.avoidance import AvoidanceController
from hrica.obstacles import Obstacle
from hrica.references.sample import ReferenceSample
from hrica.safety import PerceptionWatchdog, SafetyLayer, SpeedSeparationMonitor
from hrica.state import RobotState

D_S = 0.08  # [m]: d_s of EvasionParameters, the guard's "inside" distance


class _Failing(AvoidanceController):
    """The paper's controller whose every step raises (Coal or Pinocchio failing)."""

    def step(self, *args, **kwargs):
        raise RuntimeError("injected controller failure")


@pytest.fixture(scope="module")
def robot():
    return hrica.load_robot("dia10_left")


def _hold_reference(state: RobotState) -> ReferenceSample:
    return ReferenceSample(state.ee_position, np.zeros(3), state.ee_quaternion, np.zeros(3))


def _close_pairs(robot, state, obstacles):
    d = LinkDistanceCalculator(robot, 0.4).compute(state, obstacles)
    return [
        (d.links[i], k)
        for i, k in zip(*np.nonzero(d.distances < D_S), strict=True)
        if np.linalg.norm(d.gradients[i, k]) > 1e-6
    ]


def _worst_change(robot, state, obstacles, u, pairs, dt=1e-4) -> float:
    """min over ``pairs`` of Coal's distance change [m] after u Δt on the manifold."""
    after = RobotState(robot, pin.integrate(robot.model, state.q, u * dt))
    return min(
        _coal_distance(after, link, obstacles[k]) - _coal_distance(state, link, obstacles[k])
        for link, k in pairs
    )


def test_soak_424242_ssm_scenario_51_never_moves_the_arm_into_the_person(robot):
    from hrica.safety.soak import SoakConfig, run_scenario

    cfg = SoakConfig(
        scenarios=100, seed=424242, duration_s=1.0, kinect_every=10, fault_probability=0.5,
        safety="ssm", human_speed=(1.0, 1.6),
    )  # fmt: skip
    res = run_scenario(robot, cfg, 51)
    assert res.collisions > 50  # the person does walk into the arm (the scenario still bites)
    assert res.watchdog_stops >= 1  # and the intrusion stop happens in contact
    assert res.robot_approach_contacts == 0
    assert res.nonfinite_commands == 0 and res.velocity_limit_violations == 0


def test_a_failed_controller_stop_never_moves_a_link_inside_d_s_further_in(robot):
    """Random scenes (seeds 31000…), the arm moving at a random command when the controller
    fails: the stop ramp alone moves some link inside d_s further in, the guarded stop none."""
    ssm = SpeedSeparationMonitor(robot)
    ramp_only_in, checked = 0, 0
    for seed in range(31000, 31060):
        state, obstacles, u_prev = _scene(robot, seed, 3)
        pairs = _close_pairs(robot, state, obstacles)
        if not pairs:
            continue
        layer = SafetyLayer(_Failing(robot), ssm=ssm, fallback=None)
        layer.ramp.reset(u_prev)
        ramp = layer.ramp.__class__(layer.ramp.deceleration, layer.dt, u_prev)(np.zeros(robot.nv))
        safe = layer.step(state, _hold_reference(state), obstacles, 0.0)
        assert safe.mode == 2  # STOP
        assert np.isfinite(safe.u).all()
        assert np.all(np.abs(safe.u) <= robot.velocity_limit + 1e-12)
        # first order: ∇ηᵀu dt ≥ 0; the second-order term of a 1e-4 s step is < 1e-7 m
        assert _worst_change(robot, state, obstacles, safe.u, pairs) >= -1e-7, seed
        ramp_only_in += _worst_change(robot, state, obstacles, ramp, pairs) < -1e-6
        checked += 1
    assert checked >= 15
    assert ramp_only_in >= 3  # the test can fail: the ramp alone pushes into the person


def test_a_watchdog_stop_on_stale_obstacles_holds_still_next_to_a_person(robot):
    """No frame for longer than the watchdog's max age: the obstacles are the last ones seen,
    one of them within d_s. Where the person is now is unknown, so the arm holds still; with
    nobody within d_s the stop ramp decelerates as before."""
    state = RobotState(robot, robot.q_home)
    cap = next(c for c in state.capsules() if c.name == "left_link_b_0")
    u_prev = np.full(robot.nv, 0.3)
    for gap, moving in ((0.02, False), (0.5, True)):
        centre = 0.5 * (cap.a + cap.b) + np.array([0.0, 0.0, cap.radius + 0.1 + gap])
        person = Obstacle.from_shape(coal.Sphere(0.1), pin.SE3(np.eye(3), centre), human=True)
        layer = SafetyLayer(
            AvoidanceController(robot),
            ssm=SpeedSeparationMonitor(robot),
            watchdog=PerceptionWatchdog(0.1),
        )
        layer.ramp.reset(u_prev)
        safe = layer.step(state, _hold_reference(state), [person], 1.0)
        assert safe.scale == 0.0  # the watchdog stops the arm (no data)
        if moving:
            assert np.all(np.abs(safe.u) > 0)  # decelerating, not held
            assert np.all(np.abs(safe.u) < np.abs(u_prev))
        else:
            np.testing.assert_array_equal(safe.u, np.zeros(robot.nv))


def test_a_stop_with_an_unmeasurable_obstacle_next_to_the_arm_holds_still(robot):
    """A ``coal`` fault during a stop: an obstacle with a geometry Coal cannot query. The
    guard cannot tell which way is in, so the command is 0."""
    import copy

    state, obstacles, u_prev = _scene(robot, 31999, 2)
    bad = copy.copy(obstacles[0])
    bad.geometry = object()
    layer = SafetyLayer(_Failing(robot), ssm=SpeedSeparationMonitor(robot), fallback=None)
    layer.ramp.reset(u_prev)
    safe = layer.step(state, _hold_reference(state), [bad, obstacles[1]], 0.0)
    np.testing.assert_array_equal(safe.u, np.zeros(robot.nv))


def test_the_layer_without_ssm_keeps_the_plain_stop_ramp(robot):
    """No SSM (the soak's ``off``/``watchdog`` layers): no guard, the ramp as before."""
    state, obstacles, u_prev = _scene(robot, 31000, 3)
    layer = SafetyLayer(_Failing(robot), fallback=None)
    layer.ramp.reset(u_prev)
    want = layer.ramp.__class__(layer.ramp.deceleration, layer.dt, u_prev)(np.zeros(robot.nv))
    safe = layer.step(state, _hold_reference(state), obstacles, 0.0)
    np.testing.assert_allclose(safe.u, np.clip(want, -robot.velocity_limit, robot.velocity_limit))
