"""The SSM verifies the evasion command (issue #12's design caveat): the dampers' retreat may
raise joint speeds above the SSM's command, and with them the stop time T_s in S_p of every
approaching pair. With :attr:`SafetyLayer.verify_evasion` (the default) every command sent
passes the monitor's own verification on the pairs within the cutoff; without it, some of the
same cycles do not (so the check is needed, and the test can fail)."""

from __future__ import annotations

import numpy as np
import pytest

import hrica
from hrica.control.avoidance import AvoidanceController
from hrica.references.sample import ReferenceSample
from hrica.safety import EvasionLayer, SafetyLayer, SpeedSeparationMonitor
from hrica.safety.evasion import scene_fixtures
from hrica.safety.soak import capsule_obstacle
from hrica.scene import paper_environment
from hrica.state import RobotState


def _scenes(robot, count: int, seed: int):
    """Random arm configurations with a person-sized capsule 0.1–0.45 m from a random link,
    walking at it at 0.3–1.6 m/s, and a task target a few cm off."""
    rng = np.random.default_rng(seed)
    state = RobotState(robot)
    for _ in range(count):
        q = np.clip(
            robot.q_home + rng.uniform(-0.4, 0.4, robot.nq), robot.lower + 0.05, robot.upper - 0.05
        )
        state.update(q)
        caps = state.capsules()
        c = caps[rng.integers(len(caps))]
        dirn = rng.normal(size=3)
        dirn /= np.linalg.norm(dirn)
        centre = 0.5 * (c.a + c.b) + dirn * rng.uniform(0.1, 0.45)
        v = -dirn * rng.uniform(0.3, 1.6)
        half = np.array([0.0, 0.0, 0.15])
        obs = [capsule_obstacle(centre - half, centre + half, 0.08, v)]
        target = state.ee_position + rng.normal(0, 0.05, 3)
        yield q, obs, ReferenceSample(target, np.zeros(3), state.ee_quaternion, np.zeros(3))


def _run(robot, verify: bool):
    ssm = SpeedSeparationMonitor(robot)
    layer = SafetyLayer(
        AvoidanceController(robot),
        ssm=ssm,
        evasion=EvasionLayer(robot, fixtures=scene_fixtures(paper_environment())),
        verify_evasion=verify,
    )
    state = RobotState(robot)
    out = []
    for q, obs, ref in _scenes(robot, 120, seed=5):
        state.update(q)
        s = layer.step(state, ref, obs, 0.0)
        d = s.step.field.distances
        ok = ssm.admits(state, s.evasion.u, d, obs, free_pairs=False)
        out.append((ok, s.evasion.ssm_check, s.u))
    return out


@pytest.fixture(scope="module")
def robot():
    return hrica.load_robot("dia10_left")


def test_every_evasion_command_passes_the_ssm_within_the_cutoff(robot):
    checked = _run(robot, verify=True)
    assert all(ok for ok, *_ in checked)
    kinds = [k for _, k, _ in checked]
    assert "stop-time capped" in kinds  # the re-solve ran (measured: 4 of 120 scenes)
    assert "ssm command" not in kinds  # by construction the re-solve passes


def test_without_the_check_some_evasion_commands_fail_the_ssm(robot):
    unchecked = _run(robot, verify=False)
    assert not all(ok for ok, *_ in unchecked)
    assert {k for _, k, _ in unchecked} == {"unchecked"}


def test_the_check_changes_only_the_cycles_that_fail_it(robot):
    on, off = _run(robot, verify=True), _run(robot, verify=False)
    for (ok_on, kind, u_on), (ok_off, _, u_off) in zip(on, off, strict=True):
        if kind == "admissible":
            np.testing.assert_array_equal(u_on, u_off)
        else:
            assert not ok_off and ok_on
