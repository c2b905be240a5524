"""Safety log: every record survives the round trip; the plot is written; a short soak runs."""

from __future__ import annotations

import json

import numpy as np
import pytest

import hrica
from hrica import AvoidanceController
from hrica.exceptions import InvalidParameterError
from hrica.references import ConstantPose
from hrica.safety import SafetyLayer
from hrica.safety.cli import add_soak_arguments, soak_main
from hrica.safety.log import SafetyLog, load_safety_log
from hrica.safety.plot import plot_safety_log
from hrica.safety.soak import SoakConfig, run_scenario


def test_log_keeps_every_record_across_chunks_and_round_trips_npz(robot, tmp_path):
    layer = SafetyLayer(AvoidanceController(robot))
    state = hrica.RobotState(robot)
    safe = layer.step(state, ConstantPose(state.ee_position).sample(0.0), [], 0.0)
    log = SafetyLog(robot.nq, ["a", "b"], chunk=64)
    k_total = 64 * 5 + 17  # several full chunks and a partial one
    rng = np.random.default_rng(0)
    qs = rng.normal(size=(k_total, robot.nq))
    for k in range(k_total):
        log.record(k / 500, qs[k], safe, obstacles=k % 3, cycle_time=k * 1e-6, overrun=k % 7 == 0)
    path = log.save(tmp_path / "run.npz")
    data = load_safety_log(path)
    assert len(data) == k_total == log.count
    np.testing.assert_array_equal(data.t, np.arange(k_total) / 500)
    np.testing.assert_array_equal(data.q, qs)
    np.testing.assert_array_equal(data.obstacles, np.arange(k_total) % 3)
    assert data.overrun.sum() == len(range(0, k_total, 7))
    assert data.link_names == ("a", "b")


def test_loader_names_what_is_wrong_with_a_file_that_is_not_a_log(tmp_path):
    with pytest.raises(InvalidParameterError, match="cannot read"):
        load_safety_log(tmp_path / "missing.npz")
    np.savez(tmp_path / "other.npz", x=np.zeros(3))
    with pytest.raises(InvalidParameterError, match="missing fields"):
        load_safety_log(tmp_path / "other.npz")


@pytest.fixture(scope="module")
def short_soak(robot, tmp_path_factory):
    folder = tmp_path_factory.mktemp("soak")
    cfg = SoakConfig(
        scenarios=1, duration_s=0.6, start_distance=(1.5, 1.6), stop_distance=(1.3, 1.4),
        human_speed=(1.5, 1.6), kinect_every=0, fault_probability=0.0, log_dir=str(folder),
    )  # fmt: skip
    return run_scenario(robot, cfg, 0), folder


def test_short_soak_scenario_logs_every_cycle_and_stays_within_limits(short_soak):
    res, folder = short_soak
    assert res.cycles == 300 and res.log_records == 300
    assert res.nonfinite_commands == 0 and res.velocity_limit_violations == 0
    assert res.joint_limit_violations == 0 and res.collisions == 0
    data = load_safety_log(folder / "scenario_0000.npz")
    assert len(data) == 300 and np.isfinite(data.u).all()
    assert data.watchdog[0] != 0  # no data yet at t = 0: held
    assert (data.watchdog[30:] == 0).all()


def test_plot_of_a_soak_log_is_a_png(short_soak, robot, tmp_path):
    _, folder = short_soak
    out = plot_safety_log(load_safety_log(folder / "scenario_0000.npz"), tmp_path / "log.png",
                          robot.velocity_limit)  # fmt: skip
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_soak_main_writes_the_issue_keys(tmp_path, capsys):
    import argparse

    parser = argparse.ArgumentParser()
    add_soak_arguments(parser)
    args = parser.parse_args(
        ["--scenarios", "1", "--duration", "0.2", "--kinect-every", "0", "--json",
         str(tmp_path / "s.json"), "--no-progress", "--fault-probability", "0"]
    )  # fmt: skip
    assert soak_main(args) == 0
    doc = json.loads((tmp_path / "s.json").read_text())
    keys = ["scenarios", "collisions", "min_distance_m", "nonfinite_commands",
            "velocity_limit_violations", "joint_limit_violations", "watchdog_stops", "overruns",
            "log_records", "cycles"]  # fmt: skip
    assert all(k in doc for k in keys)
    assert doc["cycles"] == doc["log_records"] == 100


def test_path_clearance_keeps_every_walking_path_away_from_the_task_point():
    from hrica.scenarios.random import draw_walk as _walk
    from hrica.scenarios.random import segment_clearance as _segment_clearance

    p0 = np.array([0.816, 0.656])
    cfg = SoakConfig(path_clearance=0.5)
    for i in range(20):
        motion, _ = _walk(np.random.default_rng([0, i]), cfg, p0)
        kf = np.array([k[1:] for k in motion.keyframes])
        gaps = [_segment_clearance(kf[j], kf[j + 1], p0) for j in range(len(kf) - 1)]
        assert min(gaps) >= 0.5
