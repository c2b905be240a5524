"""The static-background setting each safety profile uses, decided in one place (issue 13):
off for the paper's profile, on for ``ssm`` / ``evade``; ``--background off|on`` wins; the
perception a run builds learns it at its first capture, and the JSON reports it."""

from __future__ import annotations

import numpy as np
import pytest

import hrica
from hrica.cli import _config, build_parser
from hrica.experiments.run import (
    ExperimentConfig,
    ExperimentResult,
    experiment_scenario,
    experiment_sensing,
    validate_config,
)
from hrica.runner import resolve_background
from hrica.safety.soak import SoakConfig
from hrica.scene.labels import HUMAN


@pytest.mark.parametrize(
    ("profile", "expected"), [("off", False), ("watchdog", False), ("ssm", True), ("evade", True)]
)
def test_the_paper_profile_has_no_background_and_the_safe_profiles_learn_one(profile, expected):
    assert resolve_background(profile) is expected
    assert SoakConfig(safety=profile).resolved_background() is expected
    for explicit in (False, True):
        assert resolve_background(profile, explicit) is explicit
    with pytest.raises(hrica.InvalidParameterError, match="background must be None"):
        SoakConfig(safety=profile, background="on")


@pytest.mark.parametrize(
    ("argv", "expected"),
    [([], False), (["--safety", "evade"], True), (["--safety", "ssm", "--background", "off"],
     False), (["--background", "on"], True)],
)  # fmt: skip
def test_the_experiment_json_reports_the_background_its_perception_learned(robot, argv, expected):
    args = build_parser().parse_args(["experiment", "3", "--cameras", "front,side", *argv])
    config = _config(args, 3)
    validate_config(config)
    scenario = experiment_scenario(config, robot)
    sensing = experiment_sensing(config, scenario)
    doc = ExperimentResult(config, {}, None).to_json_dict()
    assert doc["background"] is expected
    if not expected:
        paper = ExperimentResult(ExperimentConfig(number=3), {}, None).to_json_dict()
        assert "background" not in paper  # the paper's document is unchanged
        return
    q = robot.q_home if scenario.start is None else scenario.start
    sensing.history.append(0.0, q)
    frame = sensing.capture(0.0, q)  # the first capture learns the empty cell
    assert [b is not None for b in sensing.perception.background] == [True, True]
    # the person standing there at start-up is no background: the cell was rendered empty
    res = frame.result
    frames = sensing.rig.render(sensing.scene, 0.0, q)
    person = np.concatenate(
        [f.labels.reshape(-1)[res.pixels[res.view == k]] == HUMAN for k, f in enumerate(frames)]
    )
    assert person.any() and not np.any(res.fate[person] == hrica.perception.PointFate.BACKGROUND)
