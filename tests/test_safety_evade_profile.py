"""The ``evade`` profile: accepted everywhere ``ssm`` is, the paper's profile unchanged, and the
walk-across closed loop (a person walking across the tool's front) keeps a positive distance.

* ``safety="off"`` metrics of short runs equal the numbers main produced before this profile
  existed (hrica e7fdd3c), to 1e-9 relative;
* without people, every ``evade`` command is the paper's controller's (the dampers do not
  bind: the task yields only as far as the constraints require);
* a person walking across the front of the arm at 0.5 m/s, 1.05 m from the base, through the
  tool (ground-truth body capsules as obstacles at 30 Hz, one frame late, the soak's sensing):
  the ``ssm`` profile lets the person walk into the stopped arm, ``evade`` keeps a positive
  ground-truth distance and returns to the task.
"""

from __future__ import annotations

import numpy as np
import pytest

import hrica
from hrica import AvoidanceController
from hrica.exceptions import InvalidParameterError
from hrica.experiments.run import ExperimentConfig, run_experiment, validate_config
from hrica.geometry import capsule_distances
from hrica.safety import EvasionLayer, SafetyLayer, SpeedSeparationMonitor
from hrica.safety.evasion import scene_fixtures
from hrica.safety.soak import capsule_obstacle
from hrica.scenarios.paper import experiment_reference, experiment_start
from hrica.scene import KeyframedWalk, paper_environment
from hrica.sim import SimulatedRobot
from hrica.state import RobotState

#: ``run_experiment(ExperimentConfig(number=n, human=False, duration_s=1.0))`` on main at
#: e7fdd3c, before the evade profile (the paper's controller alone).
_PAPER = {
    1: {
        "position_error_rms_m": 0.003770197056558765,
        "position_error_max_m": 0.037869357851759995,
        "orientation_error_max": 0.04242666881907894,
        "joint_limit_margin_min_rad": 1.51445064,
        "joint_speed_ratio_max": 1.0,
    },
    2: {
        "position_error_rms_m": 2.4041142285386896e-06,
        "position_error_max_m": 3.2653854106839434e-06,
        "orientation_error_max": 5.767886637349562e-07,
        "joint_limit_margin_min_rad": 1.393376577661574,
        "joint_speed_ratio_max": 0.1613417788467952,
    },
}


@pytest.mark.parametrize("number", [1, 2])
def test_paper_profile_metrics_are_unchanged(number):
    m = run_experiment(
        ExperimentConfig(number=number, human=False, duration_s=1.0), progress=False
    ).metrics
    for key, value in _PAPER[number].items():
        assert m[key] == pytest.approx(value, rel=1e-9, abs=1e-15), key


def test_evade_is_a_profile_of_config_and_cli():
    validate_config(ExperimentConfig(safety="evade"))
    with pytest.raises(InvalidParameterError, match="evade"):
        validate_config(ExperimentConfig(safety="dodge"))
    from hrica.cli import build_parser

    args = build_parser().parse_args(["experiment", "1", "--safety", "evade"])
    assert args.safety == "evade"


def _walk_across(profile: str, speed: float | None, y: float = 1.05):
    """The walk-across closed loop (``speed`` None: nobody walks, 3 s of the task); returns
    (min ground-truth distance [m], task error 2 s after the person has passed [m], the
    commands (cycles, n) [rad/s]). The cycle's compute time plays no part (no overrun holds:
    simulated time only)."""
    robot = hrica.load_robot("dia10_left")
    dt = 1.0 / 500.0
    sim = SimulatedRobot(robot, experiment_start(1, robot), dt)
    state = RobotState(robot, sim.q)
    controller = AvoidanceController(robot, dt=dt)
    evasion = None
    if profile == "evade":
        evasion = EvasionLayer(robot, fixtures=scene_fixtures(paper_environment()), dt=dt)
    layer = SafetyLayer(controller, ssm=SpeedSeparationMonitor(robot), evasion=evasion)
    if profile == "off":
        layer = None
    reference = experiment_reference(1, robot)
    # from 1 m to the right of the tool's line to 1 m past it (the walk, shortened)
    x0, x1 = -0.35, 1.65
    passed = (x1 - x0) / speed if speed is not None else 1.0
    if speed is None:  # nobody: the person stands 3 m away and is not sensed
        x0 = x1 = 3.0
    motion = KeyframedWalk([(0.0, y, x0), (passed, y, x1), (passed + 1.0, y, x1)])
    radii = motion.model.radii
    period = 1.0 / 30.0
    next_capture, pending, obstacles = 0.0, [], []
    d_min, err_after, log = np.inf, 0.0, []
    for k in range(round((passed + 2.0) / dt)):
        t = k * dt
        state.update(sim.q)
        if speed is not None and t + 1e-12 >= next_capture:  # 30 Hz, one frame late
            next_capture += period
            ha, hb = motion.model.segments(motion.pose(t))
            v = motion.centre_velocity(t)
            frame = [capsule_obstacle(ha[j], hb[j], float(radii[j]), v) for j in range(len(ha))]
            pending.append((t + period, frame))
        while pending and pending[0][0] <= t + 1e-12:
            obstacles = pending.pop(0)[1]
        ref = reference.sample(t)
        if layer is None:
            u = controller.step(state, ref, obstacles).u
        else:
            u = layer.step(state, ref, obstacles, t).u
        log.append(u)
        assert np.isfinite(u).all() and np.all(np.abs(u) <= robot.velocity_limit + 1e-12)
        ha, hb = motion.model.segments(motion.pose(t))
        caps = state.capsules()
        ra = np.array([c.a for c in caps])[:, None]
        rb = np.array([c.b for c in caps])[:, None]
        rr = np.array([c.radius for c in caps])[:, None]
        d_min = min(d_min, float(capsule_distances(ra, rb, rr, ha[None], hb[None], radii).min()))
        if t >= passed + 2.0 - 0.1:
            err_after = max(err_after, float(np.linalg.norm(ref.p_d - state.ee_position)))
        sim.step(u)
    return d_min, err_after, np.array(log)


def test_evade_without_people_is_the_paper_controller():
    """Nobody in range: every command of the evade profile is the paper's (the dampers do not
    bind; the task yields only as far as the constraints require)."""
    *_, paper = _walk_across("off", None)
    *_, evade = _walk_across("evade", None)
    np.testing.assert_allclose(evade, paper, rtol=0, atol=1e-9)


def test_walk_across_keeps_a_positive_distance_at_half_a_metre_per_second():
    d_evade, err, _ = _walk_across("evade", 0.5)
    assert d_evade > 0.05  # measured +0.12 m (ground-truth capsules)
    assert err < 1e-3  # back on the task within 2 s of the person leaving
    d_ssm, *_ = _walk_across("ssm", 0.5)
    assert d_ssm < 0.0  # the SSM stops the arm and the person walks into it


def test_the_soak_tells_who_moved():
    """The soak's keys of issue #12: contact time equals the collision cycles × Δt (two
    independent ground-truth computations), contact cycles split into robot approaches and
    the rest, and the evade profile runs through the soak."""
    from hrica.safety.soak import MUST_BE_ZERO, SoakConfig, run_soak

    cfg = SoakConfig(
        scenarios=2, seed=3, duration_s=1.5, kinect_every=0, fault_probability=0.0,
        start_distance=(1.0, 1.1), stop_distance=(0.4, 0.5), safety="evade",
    )  # fmt: skip
    doc = run_soak(cfg, progress=False)
    for key in ("robot_approach_contacts", "contacts_robot_still_or_retreating", "contact_time_s"):
        assert key in doc
    assert "robot_approach_contacts" in MUST_BE_ZERO
    assert doc["contact_time_s"] == pytest.approx(doc["collisions"] * 0.002)
    assert doc["contacts_robot_still_or_retreating"] <= doc["collisions"]
    assert doc["nonfinite_commands"] == doc["velocity_limit_violations"] == 0
