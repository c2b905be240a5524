"""Scenarios and the one runner: a TOML scenario runs as written, the clock is simulated.

* a scenario file with its own person path and task runs through ``hrica run`` without any
  change to the package;
* overruns in simulation come only from the fault plan: none without one, exactly one per
  cycle of an injected ``overrun`` fault, whatever the machine's speed;
* the same soak seed gives the same JSON numbers twice (all but the measured times);
* the paper's scripted operator, placed in the workspace of another robot, comes within
  η_lim of the Panda and the UR5, and the link potential acts on what the Kinect sees.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import hrica
from hrica.cli import main
from hrica.control.avoidance import AvoidanceController
from hrica.exceptions import InvalidParameterError
from hrica.references import ConstantPose
from hrica.runner import CapsuleSensing, run
from hrica.safety import SafetyLayer
from hrica.safety.faults import Fault, FaultPlan
from hrica.safety.soak import SoakConfig, run_soak
from hrica.scenarios import Scenario, experiment, load_scenario
from hrica.scene import KeyframedWalk

SCENARIO_TOML = """
name = "panda cell, person from the right"
robot = "panda"
duration_s = 2.0
seed = 3
fixtures = "none"

[task]
kind = "waypoints"
frame = "tool"
points = [[0.0, 0.0, 0.0], [0.0, 0.08, 0.0], [0.0, 0.08, -0.06]]
segment_time = 0.5

[[person]]
kind = "walk"
frame = "tool"
keyframes = [[0.0, 1.2, -0.9], [1.0, 0.35, -0.35], [2.0, 0.35, -0.35]]

[[fixture]]
kind = "box"
lo = [0.4, 0.4, 0.0]
hi = [0.7, 0.7, 0.4]
"""


def test_a_toml_scenario_with_its_own_person_and_task_runs_through_hrica_run(tmp_path, capsys):
    path = tmp_path / "cell.toml"
    path.write_text(SCENARIO_TOML)
    scenario = load_scenario(path)
    robot = scenario.robot
    tool = hrica.RobotState(robot, robot.q_home).ee_position
    assert robot.name == "panda" and scenario.duration_s == 2.0 and scenario.seed == 3
    np.testing.assert_allclose(scenario.reference.waypoints[1], tool + np.array([0.0, 0.08, 0.0]))
    assert len(scenario.fixtures) == 1 and len(scenario.people) == 1
    kf = scenario.people[0].keyframes
    assert kf[1].x == pytest.approx(tool[0] + 0.35) and kf[1].y == pytest.approx(tool[1] - 0.35)

    out = tmp_path / "cell.json"
    rc = main(["run", str(path), "--sensing", "capsules", "--quiet", "--json", str(out)])
    assert rc == 0
    doc = json.loads(out.read_text())
    assert doc == json.loads(capsys.readouterr().out)
    assert doc["scenario"] == "panda cell, person from the right" and doc["robot"] == "panda"
    m = doc["metrics"]
    assert m["cycles"] == 1000 and m["nonfinite_commands"] == 0
    assert m["joint_speed_ratio_max"] <= 1 + 1e-9
    # the person came within η_lim: the link potential saw them
    assert m["min_link_obstacle_distance_m"] is not None
    assert m["min_link_obstacle_distance_m"] < AvoidanceController(robot).field.eta_lim
    assert m["min_human_distance_m"] > 0.0


def test_a_scenario_file_with_a_mistake_says_what_is_wrong(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('robot = "panda"\ncolour = "red"\n[task]\nposition = [0, 0, 1]\n')
    with pytest.raises(InvalidParameterError, match=r"unknown scenario keys.*colour"):
        load_scenario(bad)
    bad.write_text('robot = "panda"\n[task]\nkind = "circle"\n')
    with pytest.raises(InvalidParameterError, match=r"task\.kind must be"):
        load_scenario(bad)
    bad.write_text('robot = "panda"\n[task]\nposition = [0, 1]\n')
    with pytest.raises(InvalidParameterError, match=r"task.position must be a list of 3"):
        load_scenario(bad)
    with pytest.raises(InvalidParameterError, match="not valid TOML"):
        bad.write_text("robot = \n")
        load_scenario(bad)


def test_a_scenario_refuses_a_start_of_the_wrong_size(panda):
    with pytest.raises(InvalidParameterError, match=r"start must be a finite \(7,\)"):
        Scenario(panda, ConstantPose([0.3, 0.0, 0.5]), start=np.zeros(3))


def _overrun_run(robot, faults):
    state = hrica.RobotState(robot)
    person = KeyframedWalk([(0.0, 2.0, 0.0)])
    scenario = Scenario(
        robot, ConstantPose(state.ee_position, state.ee_rotation), people=(person,),
        duration_s=0.4, faults=faults,
    )  # fmt: skip
    layer = SafetyLayer(AvoidanceController(robot, dt=scenario.dt))
    return run(scenario, sensing=CapsuleSensing(scenario), safety=layer)


def test_overruns_in_simulation_are_exactly_the_injected_ones(robot):
    clean = _overrun_run(robot, FaultPlan())
    assert clean.layer.overruns == 0
    assert clean.metrics["compute_time_ms_median"] > 0  # measured, and only reported
    faulty = _overrun_run(robot, FaultPlan([Fault("overrun", 0.1, 0.2)]))
    assert faulty.layer.overruns == 50  # 0.1 s at 500 Hz, however fast the machine is


MEASURED = {"wall_time_s", "compute_time_ms_median", "compute_time_ms_p99", "scenarios_per_s"}


def _strip(doc):
    if isinstance(doc, dict):
        return {k: _strip(v) for k, v in doc.items() if k not in MEASURED}
    if isinstance(doc, list):
        return [_strip(v) for v in doc]
    return doc


def test_the_same_soak_seed_gives_the_same_json_numbers():
    cfg = SoakConfig(scenarios=3, seed=11, duration_s=0.8, kinect_every=3, fault_probability=1.0,
                     start_distance=(1.5, 1.6), stop_distance=(1.3, 1.4))  # fmt: skip
    a, b = run_soak(cfg, progress=False), run_soak(cfg, progress=False)
    assert a["details"]["kinect_scenarios"] == 1 and a["details"]["faults_injected"]
    assert _strip(a) == _strip(b)
    assert math.isfinite(a["compute_time_ms_median"]) and a["compute_time_ms_p99"] > 0


@pytest.mark.parametrize("name", ["panda", "ur5"])
def test_experiment_1_brings_the_operator_within_eta_lim_of_other_robots(name):
    robot = hrica.load_robot(name)
    scenario = experiment(1, robot, duration_s=4.0)
    from hrica.runner import KinectSensing

    res = run(scenario, sensing=KinectSensing(scenario))
    m = res.metrics
    eta = AvoidanceController(robot).field.eta_lim
    assert np.isfinite(m["min_link_obstacle_distance_m"])  # the Kinect saw them near the arm
    assert m["min_link_obstacle_distance_m"] < eta
    assert m["min_human_distance_m"] < eta
    assert m["nonfinite_commands"] == 0 and m["joint_speed_ratio_max"] <= 1 + 1e-9
