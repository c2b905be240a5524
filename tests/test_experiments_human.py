"""The paper's experiments with the operator: avoidance keeps a distance, the task recovers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hrica.experiments import ExperimentConfig, run_experiment
from hrica.scenarios.paper import experiment_human


@pytest.fixture(scope="module")
def exp1_runs():
    runs = {}
    for avoidance in (False, True):
        config = ExperimentConfig(number=1, avoidance=avoidance, duration_s=12.0)
        runs[avoidance] = run_experiment(config, progress=False)
    return runs


def test_without_avoidance_the_operator_reaches_into_the_arm(exp1_runs):
    m = exp1_runs[False].metrics
    assert m["min_human_distance_m"] < 0.0  # the scripted hand passes through the still arm


def test_with_avoidance_the_robot_never_touches_the_operator(exp1_runs):
    m = exp1_runs[True].metrics
    assert m["min_human_distance_m"] > 0.03
    assert m["min_human_distance_m"] > exp1_runs[False].metrics["min_human_distance_m"] + 0.05
    assert m["time_below_0.1m_s"] < exp1_runs[False].metrics["time_below_0.1m_s"]


def test_task_error_rises_only_while_the_operator_is_near_and_recovers(exp1_runs):
    res = exp1_runs[True]
    log, m = res.log, res.metrics
    e = np.linalg.norm(log.e_p, axis=1)
    leave = m["human_leaves_at_s"]
    assert m["position_error_after_human_leaves_m"] < 1e-4
    settled = (log.t > 1.0) & (log.t < 2.0)  # p0 reached, operator still far
    assert e[settled].max() < 1e-4
    near = (log.t > 2.5) & (log.t < leave)
    assert e[near].max() > 10 * e[settled].max()  # the reaction is visible in the task error
    assert e.max() < 0.05


def test_commands_are_finite_and_within_limits_with_the_operator(exp1_runs):
    for res in exp1_runs.values():
        assert res.metrics["nonfinite_commands"] == 0
        assert res.metrics["joint_speed_ratio_max"] <= 1 + 1e-9
        assert res.metrics["joint_limit_margin_min_rad"] > 0


def test_json_carries_the_human_metrics(exp1_runs, tmp_path):
    path = exp1_runs[True].write_json(tmp_path / "e1.json")
    doc = json.loads(path.read_text())
    assert doc["human"] is True and doc["avoidance"] is True and doc["filter"] == "exact"
    for key in ("min_human_distance_m", "time_below_0.1m_s",
                "position_error_after_human_leaves_m", "cycle_time_median_us",
                "cycle_time_p99_us"):  # fmt: skip
        assert isinstance(doc["metrics"][key], float)


def test_experiment_2_first_approach_is_avoided_and_tracking_resumes():
    human = experiment_human(2)
    first_leave = human.windows[0][1] + human.walk_time
    config = ExperimentConfig(number=2, duration_s=first_leave + human.pause)
    res = run_experiment(config, progress=False)
    assert res.metrics["min_human_distance_m"] > 0.03
    log = res.log
    e = np.linalg.norm(log.e_p, axis=1)
    back = log.t > first_leave + 1.2  # away, before the next approach
    assert e[back].max() < 3e-3  # the rectangle's ordinary tracking error
    assert res.metrics["nonfinite_commands"] == 0


def test_cli_offers_exactly_the_filters_the_experiments_accept():
    from hrica.cli import build_parser
    from hrica.experiments.run import FILTERS

    parser = build_parser()
    for name in FILTERS:
        assert parser.parse_args(["experiment", "1", "--filter", name]).filter == name
    with pytest.raises(SystemExit):
        parser.parse_args(["experiment", "1", "--filter", "ellipsoids"])
