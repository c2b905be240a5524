"""Who moved: the robot-induced rate of the ground-truth distance (hrica.runner.contact).

A robot link pushed into a standing person is a robot approach; the same link pulled back out,
or a person walking into a still robot, is not; the rate equals the finite difference of the
closest pair's capsule distance with the person frozen.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

import hrica
from hrica.geometry import capsule_distances
from hrica.runner.contact import contact_keys, contact_rates
from hrica.scene import KeyframedWalk
from hrica.state import RobotState


def _person_at_the_tool(robot, offset):
    """A person standing with the torso ``offset`` [m] beyond the tool along +x."""
    state = RobotState(robot, robot.q_home)
    tool = state.ee_position
    return KeyframedWalk([(0.0, tool[0] + offset, tool[1])])


def _moving_tool(robot, direction, steps=50, dt=0.002):
    """q_k moving the tool along ``direction`` at 0.2 m/s (resolved rates)."""
    state = RobotState(robot, robot.q_home)
    qs = [robot.q_home.copy()]
    for _ in range(steps - 1):
        state.update(qs[-1])
        J = state.jacobian()[:3]
        u = np.linalg.pinv(J) @ (0.2 * np.asarray(direction, float))
        qs.append(pin.integrate(robot.model, qs[-1], u * dt))
    return np.arange(steps) * dt, np.array(qs)


def test_a_link_pushed_into_a_person_is_a_robot_approach():
    robot = hrica.load_robot("dia10_left")
    person = _person_at_the_tool(robot, 0.2)
    t, q = _moving_tool(robot, (1.0, 0.0, 0.0))
    rates = contact_rates(robot, [person], t, q)
    keys = contact_keys(rates)
    assert np.nanmin(rates.distance) <= 0.0
    assert keys["robot_approach_contacts"] > 0
    assert np.nanmin(rates.rate) < -0.1  # ≈ −0.2 m/s: the tool's speed toward the torso


def test_a_link_pulled_out_or_a_person_walking_in_is_not():
    robot = hrica.load_robot("dia10_left")
    person = _person_at_the_tool(robot, 0.2)
    t, q = _moving_tool(robot, (-1.0, 0.0, 0.0))
    keys = contact_keys(contact_rates(robot, [person], t, q))
    assert keys["robot_approach_contacts"] == 0
    assert keys["contacts_robot_still_or_retreating"] > 0
    assert keys["contact_time_s"] > 0
    # the robot still, the person walks into it: contact, but the robot did not move
    state = RobotState(robot, robot.q_home)
    x, y = state.ee_position[:2]
    walker = KeyframedWalk([(0.0, x + 0.6, y), (0.1, x + 0.15, y)])
    t = np.arange(60) * 0.002
    q = np.repeat(robot.q_home[None], len(t), axis=0)
    keys = contact_keys(contact_rates(robot, [walker], t, q))
    assert keys["robot_approach_contacts"] == 0
    assert keys["contact_time_s"] > 0


def test_the_rate_is_the_finite_difference_of_the_closest_pair():
    robot = hrica.load_robot("dia10_left")
    person = _person_at_the_tool(robot, 0.24)
    t, q = _moving_tool(robot, (1.0, 0.0, 0.2), steps=20)
    rates = contact_rates(robot, [person], t, q, near=0.2)
    k = int(np.flatnonzero(np.isfinite(rates.rate))[0])
    state = RobotState(robot)
    a, b = person.model.segments(person.pose(float(t[k])))

    def pair_distances(qq):
        state.update(qq)
        caps = state.capsules()
        ra = np.array([c.a for c in caps])[:, None]
        rb = np.array([c.b for c in caps])[:, None]
        rr = np.array([c.radius for c in caps])[:, None]
        return capsule_distances(ra, rb, rr, a[None], b[None], person.model.radii[None])

    d0, d1 = pair_distances(q[k]), pair_distances(q[k + 1])
    m = d0 <= 0.2
    assert np.isclose(rates.rate[k], ((d1 - d0) / rates.dt)[m].min(), atol=1e-9)
