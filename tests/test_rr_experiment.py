"""The paper's experiments against a remote robot: serve-sim child process, perception worker."""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("RobotRaconteur", reason="needs the rr extra (robotraconteur)")
pytest.importorskip("RobotRaconteurCompanion", reason="needs robotraconteurcompanion")

import hrica
from hrica.cli import main
from hrica.experiments import ExperimentConfig, experiment_start, run_experiment
from hrica.experiments import remote as remote_mod
from hrica.experiments.remote import run_remote_experiment
from hrica.experiments.sensing_worker import JointRing, SensingWorker, SensingWorkerError
from hrica.experiments.tasks import experiment_human
from hrica.geometry import capsule_distances
from hrica.rr import ServiceLostError, SimServiceProcess


def _children() -> set[int]:
    """Pids of the live (not zombie) child processes of this process.

    Multiprocessing's own resource tracker (started once per process by ``spawn``, exits with
    it) is not counted.
    """
    me = os.getpid()
    out = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if int(fields[1]) == me and fields[0] != "Z":
            cmdline = (d / "cmdline").read_bytes().replace(b"\0", b" ")
            if b"multiprocessing.resource_tracker" not in cmdline:
                out.add(int(d.name))
    return out


@pytest.fixture(scope="module")
def service():
    with SimServiceProcess("dia10_left") as proc:
        yield proc


def test_joint_ring_returns_samples_in_order_and_skips_rows_about_to_be_overwritten():
    ring = JointRing.create(mp.get_context("spawn"), n=2, capacity=16)
    for i in range(5):
        ring.write(0.1 * i, [i, -i])
    t, q, c = ring.read_since(0)
    assert c == 5
    np.testing.assert_allclose(t, 0.1 * np.arange(5))
    np.testing.assert_allclose(q, np.c_[np.arange(5), -np.arange(5)])
    t, q, c = ring.read_since(5)
    assert c == 5 and t.size == 0 and q.shape == (0, 2)
    for i in range(5, 40):  # wraps around twice
        ring.write(0.1 * i, [i, -i])
    t, q, c = ring.read_since(5)
    assert c == 40
    np.testing.assert_allclose(q[:, 0], np.arange(40 - 16 + 8, 40))  # the newest, in order
    np.testing.assert_allclose(t, 0.1 * q[:, 0])


def test_sensing_worker_reports_a_bad_configuration_as_our_error_and_is_reaped():
    before = _children()
    with pytest.raises(SensingWorkerError, match="failed to start"):
        SensingWorker(ExperimentConfig(1, resolution="7x3"), 8)
    assert _children() <= before


def test_remote_experiment_1_with_the_operator_avoids_with_finite_commands(service):
    # the operator arrives after ≈ 2.4 s; 6 s leaves a loaded machine (perception at a few
    # frames/s, see hrica._realtime) time to see it near the arm
    config = ExperimentConfig(1, duration_s=6.0)
    before = _children()
    result = run_remote_experiment(config, service.url, progress=False)
    assert _children() <= before  # the worker process is gone
    m, log = result.metrics, result.log
    assert m["nonfinite_commands"] == 0
    assert m["joint_speed_ratio_max"] <= 1.0 + 1e-9  # the service refuses anything above
    assert m["loop_cycles"] == m["cycles"] + m["loop_hold_cycles"]  # holds are not logged
    assert m["cycles"] == len(log.t) > 0
    assert np.all(np.diff(log.t) > 0)
    assert log.t[-1] < 6.0
    # the operator was seen, and the obstacles were used causally (captured before use)
    assert m["perception_frames_used"] >= 1
    assert np.all(result.perception_latency_s > 0)
    # near the arm, unless the perception process was starved: the loop and the robot run in
    # the real-time class, the perception gets what is left (a few frames/s, 0.1-0.3 s late
    # on the loaded 2-core machine; see hrica._realtime)
    starved = m["perception_latency_median_ms"] > 100.0
    assert np.isfinite(m["min_link_obstacle_distance_m"]) or starved
    assert np.all(np.isfinite(log.human_distance))
    robot = hrica.load_robot("dia10_left")
    assert np.all(log.q >= robot.lower) and np.all(log.q <= robot.upper)
    # the batched ground truth equals the per-cycle capsule distances of run_experiment
    walk, state = experiment_human(1), hrica.RobotState(robot)
    for k in np.linspace(0, len(log.t) - 1, 7).astype(int):
        state.update(log.q[k])
        ha, hb = walk.model.segments(walk.pose(log.t[k]))
        best = min(
            capsule_distances(c.a, c.b, c.radius, ha, hb, walk.model.radii).min()
            for c in state.capsules()
        )
        assert log.human_distance[k] == pytest.approx(best, abs=1e-12)
    # regulation at p0 held while the operator stood at 0.2–0.3 m
    assert m["position_error_final_m"] < 0.01
    doc = result.to_json_dict()
    assert doc["robot_url"] == service.url
    assert 0 < doc["loop_rate_hz"] <= 500 * 1.05
    assert 0 <= doc["overrun_fraction"] <= 1


def test_remote_regulation_without_operator_matches_the_local_final_error(service):
    config = ExperimentConfig(1, duration_s=2.0, human=False)
    remote = run_remote_experiment(config, service.url, progress=False)
    local = run_experiment(config, progress=False)
    robot = hrica.load_robot("dia10_left")
    # the robot was first moved to the experiment's θ(0)
    np.testing.assert_allclose(remote.log.q[0], experiment_start(1, robot), atol=2e-3)
    mr, ml = remote.metrics, local.metrics
    assert mr["nonfinite_commands"] == 0
    assert mr["position_error_final_m"] < 1e-6 and ml["position_error_final_m"] < 1e-6
    assert abs(mr["position_error_final_m"] - ml["position_error_final_m"]) < 1e-6
    assert abs(mr["orientation_error_final"] - ml["orientation_error_final"]) < 1e-6
    # the same transient: the initial error and its peak agree
    assert mr["position_error_max_m"] == pytest.approx(ml["position_error_max_m"], rel=0.05)


def test_killing_the_service_mid_run_raises_service_lost_and_leaves_no_child(monkeypatch):
    svc = SimServiceProcess("dia10_left")
    killed = threading.Event()
    original = remote_mod.move_to

    def move_then_arm_the_kill(*args, **kwargs):
        out = original(*args, **kwargs)
        timer = threading.Timer(1.0, lambda: (svc.kill(), killed.set()))
        timer.daemon = True
        timer.start()
        return out

    monkeypatch.setattr(remote_mod, "move_to", move_then_arm_the_kill)
    before = _children() - {svc.pid}
    try:
        with pytest.raises(ServiceLostError, match="lost the robot service"):
            run_remote_experiment(ExperimentConfig(1, duration_s=30.0), svc.url, progress=False)
        assert killed.is_set()
    finally:
        svc.kill()
    assert mp.active_children() == []
    assert _children() <= before


def test_cli_experiment_against_no_service_exits_nonzero_with_the_message(capsys):
    url = "rr+tcp://127.0.0.1:9/?service=robot"  # the discard port: nothing serves it
    rc = main(["experiment", "1", "--no-human", "--duration", "1", "--quiet", "--robot-url", url])
    assert rc != 0
    err = capsys.readouterr().err
    assert "hrica: error:" in err and "cannot connect to a robot at" in err
