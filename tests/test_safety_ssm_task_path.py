"""The case the paper's controller cannot handle: a person standing in the task's path.

The end-effector repulsion moves the tool by at most v_max/K_p = 5 mm against the position law,
so a reference that runs through a person drives the tool into them. The SSM layer slows the
arm as the separation approaches S_p and stops it before contact.
"""

from __future__ import annotations

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica import AvoidanceController
from hrica.geometry import capsule_distances
from hrica.obstacles import Obstacle
from hrica.references import WaypointPath
from hrica.safety import SafetyLayer, SpeedSeparationMonitor

DT = 1 / 500


def _person_in_path(robot):
    """A standing torso (capsule r = 0.15 m) 0.55 m ahead of the tool along −y, in the path."""
    state = hrica.RobotState(robot)
    p0 = state.ee_position
    centre = p0 + np.array([0.0, -0.70, 0.0])
    half = np.array([0.0, 0.0, 0.35])
    a, b = centre - half, centre + half
    shape = coal.Capsule(0.15, 0.7)
    obstacle = Obstacle.from_shape(shape, pin.SE3(np.eye(3), centre), label="person", human=True)
    path = WaypointPath(np.array([p0, p0 + np.array([0.0, -0.50, 0.0])]), 2.0, loop=False)
    return state, obstacle, path, (a, b, 0.15)


def _run(robot, with_ssm):
    state, obstacle, path, (a, b, r) = _person_in_path(robot)
    ctrl = AvoidanceController(robot)
    layer = SafetyLayer(ctrl, ssm=SpeedSeparationMonitor(robot) if with_ssm else None)
    q = robot.q_home.copy()
    d_min, sep_ok = np.inf, True
    for k in range(round(2.5 / DT)):
        t = k * DT
        safe = layer.step(state, path.sample(t), [obstacle], t, q=q)
        u = layer.finish_cycle(0.0)
        assert np.isfinite(u).all() and np.all(np.abs(u) <= robot.velocity_limit * (1 + 1e-9))
        caps = state.capsules()
        d = min(float(capsule_distances(c.a, c.b, c.radius, a, b, r)) for c in caps if c.joint)
        d_min = min(d_min, d)
        if safe.ssm is not None and safe.ssm.separation < safe.ssm.protective_distance - 1e-9:
            # below S_p the robot may only move away (scale ≤ the allowed one)
            sep_ok &= bool(safe.ssm.scale < 1.0 or np.allclose(u, 0))
        q = pin.integrate(robot.model, q, u * DT)
    return d_min, sep_ok


@pytest.mark.parametrize("robot_name", ["dia10_left"])
def test_ssm_stops_the_arm_before_a_person_standing_in_the_task_path(robot_name):
    robot = hrica.load_robot(robot_name)
    d_off, _ = _run(robot, with_ssm=False)
    d_on, ok = _run(robot, with_ssm=True)
    assert d_off < 0.0  # the paper's controller drives the tool into the person
    # the SSM layer stops it before the separation falls below S_p (≈ 0.33 m at rest for a
    # person assumed to approach at 1.6 m/s), and never moves toward the person below S_p
    assert d_on > 0.3
    assert ok
