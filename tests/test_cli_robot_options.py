"""Every command that takes a robot takes it the same way: ``--robot NAME|PATH`` + SRDF/locks."""

from __future__ import annotations

import argparse
import json
import pickle

import pytest

import hrica
from hrica.cli import _config, build_parser, main
from hrica.robots import RobotSpec
from hrica.robots.example_robot_data import example_robot_data_share

ROBOTS = example_robot_data_share() / "example-robot-data" / "robots"
UR5 = ROBOTS / "ur_description/urdf/ur5_robot.urdf"
UR5_SRDF = ROBOTS / "ur_description/srdf/ur5.srdf"
HOME = ["0", "-1.2", "1.6", "-1.9", "-1.5708", "0"]
ROBOT_OPTIONS = {"--robot", "--srdf", "--ee-frame", "--package-dir", "--lock", "--home"}


def _options(parser: argparse.ArgumentParser, command: str) -> set[str]:
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return {s for a in sub.choices[command]._actions for s in a.option_strings}


@pytest.mark.parametrize("command", ["experiment", "demo", "record-sim", "replay",
                                     "calibrate-camera", "serve-sim"])  # fmt: skip
def test_every_robot_command_has_the_same_robot_options(command):
    assert ROBOT_OPTIONS <= _options(build_parser(), command)
    assert ROBOT_OPTIONS - {"--robot"} <= _options(build_parser(), "robot")


def test_demo_builds_the_robot_spec_from_srdf_and_locks():
    args = build_parser().parse_args(
        ["demo", "--robot", str(UR5), "--srdf", str(UR5_SRDF), "--lock", "wrist_3_joint=0.5"]
    )
    spec = _config(args, 1).robot
    assert spec == RobotSpec(str(UR5), srdf=str(UR5_SRDF), locked_joints=(("wrist_3_joint", 0.5),))
    assert pickle.loads(pickle.dumps(spec)) == spec  # the remote run's worker process gets it
    robot = hrica.load_robot(spec)
    assert robot.nq == 5 and "wrist_3_joint" not in robot.model.names
    # no option: the name alone, so the result JSON is the same as before
    assert _config(build_parser().parse_args(["demo"]), 2).robot == "dia10_left"


def test_experiment_on_a_urdf_with_srdf_and_home_equals_the_named_robot(tmp_path, capsys):
    by_path, named = tmp_path / "path.json", tmp_path / "named.json"
    common = ["--no-human", "--duration", "0.1", "--quiet"]
    argv = ["experiment", "1", "--robot", str(UR5), "--srdf", str(UR5_SRDF), "--home", *HOME]
    assert main([*argv, *common, "--json", str(by_path)]) == 0
    assert main(["experiment", "1", "--robot", "ur5", *common, "--json", str(named)]) == 0
    capsys.readouterr()
    a, b = json.loads(by_path.read_text()), json.loads(named.read_text())
    assert a["robot"] == str(UR5) and b["robot"] == "ur5" and "robot_options" not in b
    assert a["robot_options"] == {"srdf": str(UR5_SRDF), "home": [float(x) for x in HOME]}

    def simulated(m: dict) -> dict:  # the measured compute times differ run to run
        return {k: v for k, v in m.items() if not k.startswith(("cycle_time", "compute_time"))}

    assert simulated(a["metrics"]) == simulated(b["metrics"]) and len(simulated(a["metrics"])) > 5


def test_srdf_on_a_registered_robot_is_a_clear_error(capsys):
    argv = ["experiment", "1", "--robot", "panda", "--srdf", str(UR5_SRDF), "--quiet"]
    assert main(argv) == 2
    assert "apply to a URDF path, not to the registered robot 'panda'" in capsys.readouterr().err
