"""One timing base: Scenario, ExperimentConfig and SoakConfig share and check the same fields.

* the three are :class:`~hrica.scenarios.Timing` values with their own default durations, and
  every one refuses the same bad timing (NaN, inf, ≤ 0 rates or duration, negative latency)
  with the same message;
* ``timing()`` hands a configuration's timing to a scenario unchanged: the soak's scenario
  and Experiment 1's scenario carry the configuration's rates, latency and seed;
* the soak JSON's ``parameters`` still list every field of the configuration;
* ``positive_int`` refuses what is not a whole number ≥ 1, bools included.
"""

from __future__ import annotations

import math
from dataclasses import fields

import numpy as np
import pytest

import hrica
from hrica._validation import positive_int
from hrica.exceptions import InvalidParameterError
from hrica.experiments.run import ExperimentConfig, experiment_scenario, validate_config
from hrica.references import ConstantPose
from hrica.safety.soak import SoakConfig, summarise
from hrica.scenarios import Scenario, Timing, soak_scenario

BAD = [
    ("duration_s", 0.0),
    ("duration_s", math.inf),
    ("control_rate_hz", -500.0),
    ("control_rate_hz", math.nan),
    ("sensor_rate_hz", 0.0),
    ("perception_latency_s", -0.01),
    ("perception_latency_s", math.nan),
]


def _scenario(robot, **timing):
    state = hrica.RobotState(robot)
    return Scenario(robot, ConstantPose(state.ee_position, state.ee_rotation), **timing)


def test_the_three_configurations_are_one_timing_with_their_own_durations(robot):
    names = [f.name for f in fields(Timing)]
    assert names == ["duration_s", "seed", "control_rate_hz", "sensor_rate_hz",
                     "perception_latency_s"]  # fmt: skip
    scenario = _scenario(robot)
    for value, duration in ((scenario, 10.0), (SoakConfig(), 2.5), (ExperimentConfig(), None)):
        assert isinstance(value, Timing)
        assert value.duration_s == duration
        assert (value.seed, value.control_rate_hz, value.sensor_rate_hz) == (0, 500.0, 30.0)
        assert value.perception_latency_s == pytest.approx(1 / 30)
        assert value.dt == 1 / 500
    # the per-experiment defaults are still filled in
    assert ExperimentConfig(2).resolved_duration() == 24.0
    assert ExperimentConfig(1, duration_s=3.0).resolved_duration() == 3.0


@pytest.mark.parametrize(("key", "value"), BAD)
def test_every_configuration_refuses_the_same_bad_timing(robot, key, value):
    message = f"{key} must be"
    with pytest.raises(InvalidParameterError, match=message):
        _scenario(robot, **{key: value})
    with pytest.raises(InvalidParameterError, match=message):
        SoakConfig(**{key: value})
    with pytest.raises(InvalidParameterError, match=message):
        validate_config(ExperimentConfig(**{key: value}))


def test_timing_goes_to_the_scenario_unchanged(robot):
    cfg = SoakConfig(scenarios=1, seed=7, duration_s=0.9, control_rate_hz=250.0,
                     sensor_rate_hz=15.0, perception_latency_s=0.05)  # fmt: skip
    draw = soak_scenario(robot, cfg, 3)
    s = draw.scenario
    assert (s.duration_s, s.control_rate_hz, s.sensor_rate_hz) == (0.9, 250.0, 15.0)
    assert s.perception_latency_s == 0.05 and s.seed == 7 * 100003 + 3
    assert s.cycles == round(0.9 * 250.0)
    exp = ExperimentConfig(1, duration_s=1.5, seed=4, control_rate_hz=200.0, sensor_rate_hz=10.0)
    e = experiment_scenario(exp, robot)
    assert e.timing() == exp.timing(duration_s=1.5)
    assert cfg.timing(seed=1)["seed"] == 1 and cfg.seed == 7


def test_the_soak_json_parameters_list_every_configuration_field():
    from hrica.safety.soak import ScenarioResult

    cfg = SoakConfig(scenarios=1)
    r = ScenarioResult(0, False, [], 1.0, 10, 0, 0.5, 0, 0, 0, 0, 0, 0, 0, 1.0)
    doc = summarise([r], cfg, 1.0)
    assert set(doc["details"]["parameters"]) == {f.name for f in fields(SoakConfig)}
    assert doc["details"]["parameters"]["duration_s"] == 2.5
    assert doc["cycles"] == 10 and doc["details"]["incidents"] == 0
    assert list(doc)[:6] == ["scenarios", "collisions", "robot_approach_contacts",
                             "contacts_robot_still_or_retreating", "contact_time_s",
                             "min_distance_m"]  # fmt: skip


@pytest.mark.parametrize("bad", [0, -3, 1.5, True, "2", None, np.nan])
def test_positive_int_refuses_what_is_not_a_whole_number_of_at_least_one(bad):
    with pytest.raises(InvalidParameterError, match="n must be a positive integer"):
        positive_int(bad, "n")


def test_positive_int_returns_whole_numbers_as_int():
    assert positive_int(3, "n") == 3 and positive_int(np.int64(2), "n") == 2
    assert isinstance(positive_int(4.0, "n"), int)
