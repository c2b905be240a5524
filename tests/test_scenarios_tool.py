"""Scenarios that come to the tool (Experiment 3): the person really comes to the tool, on
the DIA10 exactly the issue's walk, on other robots relative to their tool; the config, JSON
and CLI of ``hrica experiment 3``."""

from __future__ import annotations

import numpy as np
import pytest

import hrica
from hrica.exceptions import InvalidParameterError
from hrica.experiments.run import ExperimentConfig, run_experiment, validate_config
from hrica.geometry import capsule_distances
from hrica.scenarios import SCENARIOS, TOOL_APPROACHES, tool_approach, tool_point
from hrica.state import RobotState


def _closest_to_tool(scenario, step=0.05):
    """Smallest true distance of any body capsule to the tool's capsule with the arm still
    at θ(0) over the run [m], and when [s]."""
    robot = scenario.robot
    state = RobotState(robot, scenario.q0)
    tool = max(state.capsules(), key=lambda c: c.joint)  # the last link carries the tool
    person = scenario.people[0]
    best = (np.inf, 0.0)
    for t in np.arange(0.0, scenario.duration_s, step):
        a, b = person.model.segments(person.pose(float(t)))
        d = capsule_distances(tool.a, tool.b, tool.radius, a, b, person.model.radii).min()
        best = min(best, (float(d), float(t)))
    return best


@pytest.mark.parametrize(
    ("name", "approach"),
    [(n, a) for n in ("dia10_left", "panda", "ur10") for a in TOOL_APPROACHES
     if (n, a) != ("ur10", "reach")],  # the UR10's tool at q_home is 0.37 m high: no reach
)  # fmt: skip
def test_the_person_comes_to_the_tool(name, approach):
    robot = hrica.load_robot(name)
    scenario = tool_approach(robot, approach, human_speed=1.0)
    d, t = _closest_to_tool(scenario)
    assert d < 0.2, (d, t)  # half the dampers' d_i = 0.4 m: into or at the tool
    assert scenario.leave_time < scenario.duration_s  # the person is gone before the end


def test_the_dia10_walk_across_is_the_issues_walk():
    robot = hrica.load_robot("dia10_left")
    s = tool_approach(robot, "walk_across", human_speed=0.5)
    walk = s.people[0]
    assert np.allclose(tool_point(robot), [0.816, 0.656, 1.337], atol=1e-3)
    # KeyframedWalk([(0, 1.05, -1.2), (6.4, 1.05, 2.0), (7.4, 1.05, 2.0)])
    for t, x, y in ((0.0, 1.05, -1.2), (6.4, 1.05, 2.0), (7.4, 1.05, 2.0)):
        assert np.allclose(walk.floor_state(t)[:2], (x, y), atol=1e-3)
    assert s.duration_s == pytest.approx(6.4 + 4.0)
    assert tool_approach(robot, "walk_across", human_speed=1.6).duration_s == pytest.approx(
        3.2 / 1.6 + 4.0
    )


def test_bad_options_are_refused():
    robot = hrica.load_robot("dia10_left")
    with pytest.raises(InvalidParameterError, match="walk_across"):
        tool_approach(robot, "run_at")
    with pytest.raises(InvalidParameterError, match="human_speed"):
        tool_approach(robot, human_speed=0.0)
    with pytest.raises(InvalidParameterError, match="crossing_distance"):
        validate_config(ExperimentConfig(number=3, crossing_distance=-1.0))
    with pytest.raises(InvalidParameterError, match="1, 2 or 3"):
        validate_config(ExperimentConfig(number=4))
    assert {"tool_walk_across", "tool_walk_at", "tool_reach"} <= set(SCENARIOS)


def test_experiment_3_runs_with_the_json_contract_and_cli_options():
    from hrica.cli import build_parser

    args = build_parser().parse_args(
        ["experiment", "3", "--human-speed", "1.6", "--crossing-distance", "1.1",
         "--approach", "walk_at", "--safety", "evade"]
    )  # fmt: skip
    assert (args.number, args.human_speed, args.crossing_distance) == (3, 1.6, 1.1)
    from hrica.cli import _config

    config = _config(args, 3)
    assert (config.approach, config.human_speed, config.crossing_distance) == ("walk_at", 1.6, 1.1)
    res = run_experiment(
        ExperimentConfig(number=3, human=False, duration_s=0.2, safety="evade"), progress=False
    )
    doc = res.to_json_dict()
    assert doc["experiment"] == 3 and doc["approach"] == "walk_across"
    assert doc["human_speed"] == 0.5 and "position_error_max_m" in doc["metrics"]
