"""The Robot Raconteur seam: simulated robot service in a child process, controller as client."""

from __future__ import annotations

import dataclasses
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("RobotRaconteur", reason="needs the rr extra (robotraconteur)")
pytest.importorskip("RobotRaconteurCompanion", reason="needs robotraconteurcompanion")

import hrica
from hrica.control import KinematicController
from hrica.references import ConstantPose
from hrica.rr import (
    RemoteRobot,
    RobotAuthenticationError,
    RobotConnectionError,
    RobotFaultError,
    RobotMismatchError,
    ServiceLostError,
    SimRobotServer,
    SimServiceProcess,
    password_file_line,
    read_password_file,
    run_remote_loop,
)
from hrica.sim import SimulatedRobot

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def service():
    with SimServiceProcess("dia10_left") as proc:
        yield proc


def _target(robot: hrica.Robot, q: np.ndarray) -> ConstantPose:
    state = hrica.RobotState(robot, q)
    return ConstantPose(state.ee_position + np.array([0.05, -0.04, 0.03]))


def test_regulation_over_rr_converges_like_the_local_simulation(robot, service):
    with RemoteRobot(service.url, robot, stale_timeout=0.25) as remote:
        q0 = remote.read_state().q
        reference = _target(robot, q0)
        controller = KinematicController(robot)
        errors = []
        stats = run_remote_loop(
            remote,
            controller,
            reference,
            duration_s=1.0,
            on_cycle=lambda c: errors.append(c.result.position_error_norm),
        )
        q_remote = remote.read_state().q
    # The same regulation, integrated locally from the same start, for the same duration.
    sim = SimulatedRobot(robot, q0)
    state = hrica.RobotState(robot)
    for _ in range(500):
        state.update(sim.q)
        result = controller.step(state, reference.sample(sim.t))
        sim.step(result.u)
    state.update(sim.q)
    local = controller.step(state, reference.sample(sim.t))
    state.update(q_remote)
    remote_final = controller.step(state, reference.sample(1.0))

    assert stats.cycles > 50
    assert errors[0] > 0.05  # started 7 cm away
    assert local.position_error_norm < 1e-6 and local.orientation_error_norm < 1e-6
    assert remote_final.position_error_norm < 1e-4
    assert remote_final.orientation_error_norm < 1e-4
    # Both end at the same pose; with no secondary task the joint paths agree closely too.
    assert np.abs(q_remote - sim.q).max() < 1e-2


def test_joint_name_mismatch_raises_robot_mismatch_error(service):
    panda = hrica.load_robot("panda")
    with pytest.raises(RobotMismatchError, match="has joints"):
        RemoteRobot(service.url, panda)


def test_model_velocity_limit_above_the_robot_limit_raises_robot_mismatch_error(robot, service):
    model = pin.Model(robot.model)
    model.velocityLimit = 2.0 * robot.velocity_limit
    faster = dataclasses.replace(robot, model=model)
    with pytest.raises(RobotMismatchError, match="velocity limit"):
        RemoteRobot(service.url, faster)


def test_command_timeout_stops_the_simulated_robot(robot, service):
    dt, timeout = 1.0 / 500.0, 0.020
    with RemoteRobot(service.url, robot) as remote:
        start = remote.read_state()
        u = 0.2 * robot.velocity_limit * np.where(start.q < robot.q_home, 1.0, -1.0)
        remote.send_velocity(u)  # one command, never refreshed
        applied, states = [], []
        t_end = time.perf_counter() + 0.15
        while time.perf_counter() < t_end:
            states.append(remote.read_state())
            applied.append(remote.applied_command.copy())
            time.sleep(0.001)
    assert any(np.array_equal(a, u) for a in applied)  # the command did reach the robot
    tail = states[-10:]
    assert all(np.all(s.qdot == 0.0) for s in tail)
    assert np.all(applied[-1] == 0.0)
    assert all(np.array_equal(s.q, tail[0].q) for s in tail)
    moved = tail[-1].q - start.q
    assert np.all(np.sign(moved) == np.sign(u))
    # At most timeout/Δt ticks (+ the tick the command lands in, + catch-up) applied it.
    assert np.all(np.abs(moved) <= np.abs(u) * (timeout + 3 * dt) + 1e-12)


def test_command_outside_the_velocity_limits_is_refused_and_halts(robot, service):
    with RemoteRobot(service.url, robot) as remote:
        before = remote.read_state().q
        u = np.zeros(robot.nv)
        u[2] = 1.5 * robot.velocity_limit[2]
        remote.send_velocity(u)
        with pytest.raises(RobotFaultError, match="exceeds its limit"):
            for _ in range(500):
                remote.read_state()
                time.sleep(0.001)
        after = remote.read_state().q  # no longer commanding: a plain read
        np.testing.assert_array_equal(after, before)
        with pytest.raises(RobotFaultError):
            remote.send_velocity(np.zeros(robot.nv))
        remote.enter_velocity_mode(reset_errors=True)
        remote.read_state()
        remote.send_velocity(np.zeros(robot.nv))


def test_ctrl_c_in_the_loop_halts_the_robot(robot, service):
    with RemoteRobot(service.url, robot) as remote:
        assert remote.command_mode == "velocity_command"
        reference = _target(robot, remote.read_state().q)

        def on_cycle(cycle):
            if cycle.k == 20:
                raise KeyboardInterrupt

        with pytest.raises(KeyboardInterrupt):
            run_remote_loop(remote, KinematicController(robot), reference, 5.0, on_cycle=on_cycle)
        assert remote.command_mode == "halt"
        with pytest.raises(RobotFaultError):
            remote.send_velocity(np.zeros(robot.nv))
        s0 = remote.read_state().seqno
        s = remote.read_state()
        while s.seqno < s0 + 2:  # two ticks surely after the halt
            time.sleep(0.001)
            s = remote.read_state()
        assert np.all(s.qdot == 0.0)


def test_killed_service_stops_the_client_which_reconnects_only_on_request(robot):
    proc = SimServiceProcess("dia10_left")
    try:
        remote = RemoteRobot(proc.url, robot, stale_timeout=0.1)
        reference = _target(robot, remote.read_state().q)
        after_kill = []

        def on_cycle(cycle):
            if cycle.k == 50:
                proc.kill()
            if not proc.alive():
                after_kill.append(cycle.k)

        with pytest.raises(ServiceLostError):
            run_remote_loop(remote, KinematicController(robot), reference, 5.0, on_cycle=on_cycle)
        assert after_kill and after_kill[0] == 50
        assert len(after_kill) < 100  # noticed within a few cycles (0.2 s at 500 Hz)
        with pytest.raises(ServiceLostError):
            remote.read_state()
        with pytest.raises(RobotConnectionError):
            remote.reconnect()  # nothing listens there any more
        # The service comes back (on a new port: the killed one's port lingers in TIME_WAIT):
        # the client stays lost until reconnect() is asked.
        proc = SimServiceProcess("dia10_left")
        with pytest.raises(ServiceLostError):
            remote.read_state()
        remote.reconnect(proc.url)
        s = remote.read_state()
        np.testing.assert_allclose(s.q, robot.q_home)  # a fresh simulated robot
        remote.send_velocity(np.zeros(robot.nv))
        remote.close()
    finally:
        proc.close()


def test_stalled_service_without_a_closed_connection_is_detected_by_its_seqno(robot):
    # SIGSTOP: the socket stays open and silent, as in a network cut.
    with SimServiceProcess("dia10_left") as proc:
        remote = RemoteRobot(proc.url, robot, stale_timeout=0.1)
        reference = _target(robot, remote.read_state().q)
        after_stop = []

        def on_cycle(cycle):
            if cycle.k == 50:
                os.kill(proc.pid, signal.SIGSTOP)
            if cycle.k >= 50:
                after_stop.append(cycle.k)

        try:
            with pytest.raises(ServiceLostError, match="no new robot_state"):
                run_remote_loop(
                    remote, KinematicController(robot), reference, 5.0, on_cycle=on_cycle
                )
            assert 0 < len(after_stop) < 150  # 0.1 s stale timeout ≈ 50 cycles at 500 Hz
        finally:
            os.kill(proc.pid, signal.SIGCONT)
        remote.close()


def test_unauthenticated_connection_to_an_authenticated_service_is_refused(robot, tmp_path):
    passwd = tmp_path / "robot.passwd"
    passwd.write_text("# hrica test users\n" + password_file_line("operator", "S3cret"))
    with SimServiceProcess("dia10_left", password_file=passwd) as proc:
        with pytest.raises(RobotAuthenticationError):
            RemoteRobot(proc.url, robot)
        with pytest.raises(RobotAuthenticationError):
            RemoteRobot(proc.url, robot, username="operator", password="wrong")
        with RemoteRobot(proc.url, robot, username="operator", password="S3cret") as remote:
            assert remote.read_state().q.shape == (robot.nv,)


def test_listening_beyond_loopback_requires_a_password_file(robot, tmp_path):
    with pytest.raises(hrica.InvalidParameterError, match="requires authentication"):
        SimRobotServer(robot, host="0.0.0.0", port=0)
    with pytest.raises(hrica.InvalidParameterError, match="loopback"):
        SimRobotServer(robot, host="192.0.2.7", port=0)
    bad = tmp_path / "bad.passwd"
    bad.write_text("operator not-a-digest _\n")
    with pytest.raises(hrica.InvalidParameterError, match="md5"):
        read_password_file(bad)


def test_hrica_imports_without_robotraconteur_and_hrica_rr_says_what_to_install():
    code = (
        "import sys; sys.modules['RobotRaconteur'] = None\n"
        "import hrica\n"
        "try:\n"
        "    import hrica.rr\n"
        "except hrica.HricaError as e:\n"
        "    assert isinstance(e, ImportError)\n"
        "    print(e)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    assert "pip install 'robotraconteur" in out.stdout
