"""The paper's experiments against a remote robot: serve-sim child process, perception worker."""

from __future__ import annotations

import multiprocessing as mp
import os
import signal
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("RobotRaconteur", reason="needs the rr extra (robotraconteur)")
pytest.importorskip("RobotRaconteurCompanion", reason="needs robotraconteurcompanion")

import hrica
from hrica.cli import main
from hrica.experiments import ExperimentConfig, experiment_start, run_experiment
from hrica.experiments import remote as remote_mod
from hrica.experiments.remote import (
    SlackGate,
    _ObstacleFeed,
    frame_age_metrics,
    run_remote_experiment,
)
from hrica.experiments.run import experiment_scenario, experiment_sensing
from hrica.experiments.sensing_worker import (
    FrameClusters,
    JointRing,
    SensingWorker,
    SensingWorkerError,
    _catch_up,
    worker_sensing,
)
from hrica.geometry import capsule_distances
from hrica.rr import ServiceLostError, SimServiceProcess
from hrica.safety.log import load_safety_log
from hrica.scenarios.paper import experiment_human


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


def test_worker_sensing_captures_the_local_runs_frames_at_the_same_stamps_and_points():
    # the worker feeds its samples to the runner's KinectSensing in order: the same 30 Hz
    # grid, the same first sample at or after each slot, the same noise draws and history
    config = ExperimentConfig(1, duration_s=0.3)
    robot = hrica.load_robot("dia10_left")
    scenario = experiment_scenario(config, robot)
    local = experiment_sensing(config, scenario)
    worker = worker_sensing(config, robot)
    q0 = experiment_start(1, robot)
    got_local, got_worker = [], []
    for k in range(int(0.3 * 500) + 20):  # + the local run's one-frame latency
        t = k / 500.0
        q = q0 + 0.01 * np.sin(t) * np.ones(robot.nq)
        got_local += local.poll(t, q)
        if t <= 0.3:
            got_worker += worker.poll(t, q)
    assert len(got_worker) == 10  # slots 0, 1/30, ..., 9/30 within 0.3 s
    assert [f.stamp for f in got_worker] == [f.stamp for f in got_local[:10]]
    for a, b in zip(got_worker, got_local, strict=False):
        assert len(a.obstacles) == len(b.obstacles)
        for oa, ob in zip(a.obstacles, b.obstacles, strict=True):
            np.testing.assert_array_equal(oa.points, ob.points)


def test_a_busy_worker_skips_the_slots_it_missed_instead_of_queueing_them():
    sensing = SimpleNamespace(next_capture=1 / 30, period=1 / 30)
    assert _catch_up(sensing, 0.05) == 0 and sensing.next_capture == pytest.approx(1 / 30)
    # 0.2 s behind: the next capture is the last slot at or before the newest sample
    assert _catch_up(sensing, 0.25) == 6
    assert sensing.next_capture == pytest.approx(7 / 30) and sensing.next_capture <= 0.25


class _FakeWorker:
    def __init__(self) -> None:
        self.frames: list = []

    def latest(self):
        return self.frames.pop() if self.frames else None


def _clusters(stamp: float) -> FrameClusters:
    cube = np.stack(np.meshgrid(*[np.linspace(0, 0.1, 4)] * 3), axis=-1).reshape(-1, 3)
    return FrameClusters(stamp, np.zeros(6), [cube + np.array([1.0, 0.0, 1.0])], np.zeros((1, 3)),
                         ["cluster 0"], 0.02, 20.0, 5.0, picked_up=0.0, sent=0.0,
                         received=0.0)  # fmt: skip


def test_a_frame_complete_early_is_used_at_its_stamp_plus_the_budget_and_a_late_one_at_once():
    worker = _FakeWorker()
    feed = _ObstacleFeed(worker, budget_s=1 / 30)
    worker.frames.append(_clusters(1.0))
    feed.work(1.004)  # picked up and its one octree built: complete, not yet due
    assert feed.latency == [] and not feed.release(1.03)
    assert feed.release(1.0 + 1 / 30) and feed.latency == [pytest.approx(1 / 30)]
    assert feed.current_stamp == 1.0 and len(feed.sets) == 2
    worker.frames.append(_clusters(2.0))
    feed.work(2.05)  # complete after its due time: in use at once
    assert feed.latency[-1] == pytest.approx(0.05) and feed.current_stamp == 2.0
    worker.frames.append(_clusters(1.5))  # older than the set in use: dropped
    feed.work(2.06)
    assert feed.dropped == 1 and feed.current_stamp == 2.0
    ages = frame_age_metrics(feed.ages, feed.t0)
    assert ages["frame_age_render_median_ms"] == pytest.approx(20.0)
    assert ages["frame_age_perception_median_ms"] == pytest.approx(5.0)


def test_slack_gate_defers_perception_work_to_cycles_with_slack_but_never_five_in_a_row():
    slack = [0.0015]
    gate = SlackGate(lambda: slack[0])
    assert all(gate() for _ in range(10)) and gate.deferred == 0  # 1.5 ms left: every cycle
    slack[0] = 0.0005  # 0.5 ms left: only every 5th cycle
    allowed = [gate() for _ in range(20)]
    assert allowed == [False, False, False, False, True] * 4
    assert gate.deferred == 16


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
    # no frame in use before its capture time + the latency budget (the local run's latency)
    assert np.all(result.perception_latency_s >= config.perception_latency_s - 1e-9)
    assert 0 < m["frame_age_render_median_ms"] < m["frame_age_median_ms"]
    # near the arm, unless the perception process was starved: the loop and the robot run in
    # the real-time class, the perception gets what is left (a few frames/s, 0.1-0.3 s late
    # on the loaded 2-core machine; see hrica._realtime)
    # (starved: latency over 100 ms, or under 10 frames/s where the local run has 30)
    starved = m["perception_latency_median_ms"] > 100.0 or m["perception_frames_used"] < 60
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


def test_remote_hold_is_an_incident_in_the_safety_log_file(monkeypatch, tmp_path):
    svc = SimServiceProcess("dia10_left")
    stopped = threading.Event()

    def resume_after_0_2_s():  # started now, so it is promoted with the loop's threads
        stopped.wait()
        time.sleep(0.2)
        os.kill(svc.pid, signal.SIGCONT)

    helper = threading.Thread(target=resume_after_0_2_s, daemon=True)
    helper.start()

    class SilenceAtCycle100(remote_mod.ProgressObserver):
        def __call__(self, info):
            super().__call__(info)
            if info.k == 100 and not stopped.is_set():
                os.kill(svc.pid, signal.SIGSTOP)  # its clock and sockets fall silent
                stopped.set()

    monkeypatch.setattr(remote_mod, "ProgressObserver", SilenceAtCycle100)
    path = tmp_path / "remote-log.npz"
    try:
        config = ExperimentConfig(1, duration_s=1.0, human=False)
        result = run_remote_experiment(config, svc.url, progress=False, safety_log=path)
    finally:
        stopped.set()
        helper.join()
        svc.close()
    data = load_safety_log(path)
    gaps = [i for i in data.incidents if i.kind == "state_gap"]
    assert len(gaps) == result.metrics["loop_holds"] >= 1
    assert "no new robot_state for" in gaps[0].message and "held for" in gaps[0].message
    assert 0.0 <= gaps[0].t <= data.t[-1]  # on the loop's clock, like the records
    assert len(data.t) == result.metrics["cycles"] == result.metrics["safety_log_records"]


def test_killing_the_service_mid_run_raises_service_lost_and_leaves_no_child(monkeypatch, tmp_path):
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
            run_remote_experiment(
                ExperimentConfig(1, duration_s=30.0), svc.url, progress=False,
                safety_log=tmp_path / "lost.npz",
            )  # fmt: skip
        assert killed.is_set()
    finally:
        svc.kill()
    assert mp.active_children() == []
    assert _children() <= before
    # the log up to the loss is written, ending with the halt
    data = load_safety_log(tmp_path / "lost.npz")
    assert data.incidents[-1].kind == "service_lost"
    assert "lost the robot service" in data.incidents[-1].message
    assert len(data.t) > 0 and data.incidents[-1].t >= data.t[-1]


def test_cli_experiment_against_no_service_exits_nonzero_with_the_message(capsys):
    url = "rr+tcp://127.0.0.1:9/?service=robot"  # the discard port: nothing serves it
    rc = main(["experiment", "1", "--no-human", "--duration", "1", "--quiet", "--robot-url", url])
    assert rc != 0
    err = capsys.readouterr().err
    assert "hrica: error:" in err and "cannot connect to a robot at" in err
