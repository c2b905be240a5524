"""Closed loop with the full controller: null-space avoidance, and the task recovers."""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica import AvoidanceController
from hrica.obstacles import Obstacle
from hrica.references import ConstantPose
from hrica.sim import SimulatedRobot

DT = 1 / 500


def _true_distance(state: hrica.RobotState, centre: np.ndarray, radius: float) -> float:
    """Brute-force distance of a sphere to every moving capsule (independent of Coal)."""
    best = np.inf
    for cap in state.capsules():
        if cap.joint == 0:
            continue
        ab = cap.b - cap.a
        t = np.clip((centre - cap.a) @ ab / max(ab @ ab, 1e-12), 0.0, 1.0)
        best = min(best, np.linalg.norm(centre - (cap.a + t * ab)) - cap.radius - radius)
    return float(best)


def _descending_sphere(robot, avoidance, start, end, speed=0.3, seconds=8.0, radius=0.1):
    """A sphere moves from ``start`` to ``end`` and back; returns min true distance and errors."""
    sim = SimulatedRobot(robot, robot.q_home, DT)
    state = hrica.RobotState(robot, sim.q)
    ref = ConstantPose(state.ee_position, state.ee_rotation)
    ctrl = AvoidanceController(robot, avoidance=avoidance)
    start, end = np.asarray(start, float), np.asarray(end, float)
    length = np.linalg.norm(end - start)
    direction = (end - start) / length
    d_min, errors = np.inf, []
    for k in range(int(seconds / DT)):
        t = k * DT
        s = (
            min(speed * t, length)
            if t < seconds / 2
            else max(length - speed * (t - seconds / 2), 0)
        )
        centre = start + s * direction
        obstacle = Obstacle.from_shape(coal.Sphere(radius), pin.SE3(np.eye(3), centre))
        state.update(sim.q)
        step = ctrl.step(state, ref.sample(t), [obstacle])
        assert np.isfinite(step.u).all()
        assert np.all(np.abs(step.u) <= robot.velocity_limit * (1 + 1e-9))
        sim.step(step.u)
        d_min = min(d_min, _true_distance(state, centre, radius))
        errors.append(step.control.position_error_norm)
    return d_min, np.array(errors)


def test_elbow_moves_away_from_an_obstacle_in_the_null_space(dia10_left):
    above, into = [0.33, 0.55, 1.9], [0.33, 0.55, 1.45]  # stops 4 cm inside the still arm
    d_off, _ = _descending_sphere(dia10_left, False, above, into)
    d_on, err = _descending_sphere(dia10_left, True, above, into)
    assert d_off < -0.03  # without avoidance the obstacle ends up inside the arm
    assert d_on > 0.08  # with avoidance the elbow swings away and keeps clear
    assert err.max() < 5e-3  # the task suffers only a little while the obstacle is near
    assert err[-1] < 1e-6  # and recovers after it leaves


@pytest.mark.parametrize("robot_name", ["panda"])
def test_avoidance_works_for_other_robots(robot_name):
    robot = hrica.load_robot(robot_name)
    state = hrica.RobotState(robot)
    elbow = next(c for c in state.capsules() if c.joint == 4)  # the panda elbow link
    target = (elbow.a + elbow.b) / 2
    start = target + np.array([0.0, 0.6, 0.1])
    end = target + np.array([0.0, 0.12, 0.0])
    d_off, _ = _descending_sphere(robot, False, start, end, seconds=6.0, radius=0.06)
    d_on, err = _descending_sphere(robot, True, start, end, seconds=6.0, radius=0.06)
    assert d_on > d_off + 0.03
    assert err[-1] < 1e-5


def test_without_obstacles_avoidance_changes_nothing(dia10_left):
    state = hrica.RobotState(dia10_left)
    ref = ConstantPose(state.ee_position + 0.01, state.ee_rotation).sample(0.0)
    on = AvoidanceController(dia10_left).step(state, ref, [])
    off = AvoidanceController(dia10_left, avoidance=False).step(state, ref, [])
    np.testing.assert_allclose(on.u, off.u, atol=1e-15)
    assert on.min_distance == np.inf
