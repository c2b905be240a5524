"""The Robot Raconteur seam: simulated robot service in a child process, controller as client."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest

pytest.importorskip("RobotRaconteur", reason="needs the rr extra (robotraconteur)")
pytest.importorskip("RobotRaconteurCompanion", reason="needs robotraconteurcompanion")

import hrica
from hrica.control import KinematicController
from hrica.references import ConstantPose
from hrica.rr import (
    GapHistogram,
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
    with RemoteRobot(service.url, robot, loss_timeout=0.25) as remote:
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


def test_command_timeout_stops_the_simulated_robot_after_at_most_its_state_lag_in_ticks(
    robot, service
):
    # Bounds from the robot's own tick count (seqno), not from the wall clock: the robot
    # applies a command only while it is sent for a state at most ceil(20 ms / Δt) = 10 ticks
    # old, so one command, never refreshed, moves every joint by u·Δt for 0 to 11 ticks
    # (0 when this client, starved on a busy machine, read a state already > 10 ticks old:
    # then it is sent again, for a newer state).
    dt, lag = 1.0 / 500.0, 10
    with RemoteRobot(service.url, robot) as remote:
        first = remote.read_state()
        u = 0.2 * robot.velocity_limit * np.where(first.q < robot.q_home, 1.0, -1.0)
        guard = time.perf_counter() + 60.0  # only against a hang: the bounds are in ticks
        attempt = 0
        while attempt < 50:
            attempt += 1
            start = remote.read_state()
            remote.send_velocity(u)  # sent for state start.seqno; the robot is at rest
            s = start
            while s.seqno < start.seqno + lag + 20 and time.perf_counter() < guard:
                time.sleep(0.002)
                s = remote.read_state()
            assert s.seqno >= start.seqno + lag + 20
            ticks = (s.q - start.q) / (u * dt)  # ticks the command was applied, per joint
            assert np.allclose(ticks, np.round(ticks[0]), atol=1e-6)  # one whole number for all
            assert 0 <= round(ticks[0]) <= lag + 1
            if round(ticks[0]) >= 1:
                break
        applied = remote.applied_command.copy()
    assert round(ticks[0]) >= 1, f"the robot never applied the command in {attempt} attempts"
    assert np.all(s.qdot == 0.0) and np.all(applied == 0.0)  # stopped, applying u = 0


def test_command_outside_the_velocity_limits_is_refused_and_halts(robot, service):
    with RemoteRobot(service.url, robot) as remote:
        before = remote.read_state().q
        u = np.zeros(robot.nv)
        u[2] = 1.5 * robot.velocity_limit[2]
        # the robot judges a command at its next tick only if it is fresh (≤ 20 ms, on a
        # state ≤ 10 ticks old); on a busy PC one send may arrive stale and be ignored, so
        # it is sent again on each new state, for up to 2,500 of the robot's own ticks (5 s)
        start = remote.read_state().seqno
        with pytest.raises(RobotFaultError, match="exceeds its limit"):
            while remote.read_state().seqno - start < 2500:
                remote.send_velocity(u)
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


def _children() -> set[int]:
    """Pids of the live (not zombie) child processes of this process."""
    me, out = os.getpid(), set()
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == me and fields[0] != "Z":
                out.add(int(d.name))
    return out


class _Recorder:
    """Pairs each read_state of the loop with the command sent after it (one each per cycle)."""

    def __init__(self, remote: RemoteRobot) -> None:
        self.reads: list = []
        self.sends: list = []
        read, send = remote.read_state, remote.send_velocity

        def read_state():
            s = read()
            self.reads.append((s, remote.applied_command.copy()))
            return s

        def send_velocity(u):
            self.sends.append(np.array(u, dtype=float))
            send(u)

        remote.read_state, remote.send_velocity = read_state, send_velocity


def _silence(proc: SimServiceProcess, seconds: float) -> threading.Timer:
    """SIGSTOP the service now (its clock and its sockets fall silent), SIGCONT after."""
    os.kill(proc.pid, signal.SIGSTOP)
    timer = threading.Timer(seconds, os.kill, (proc.pid, signal.SIGCONT))
    timer.daemon = True
    timer.start()
    return timer


def test_service_silent_for_0_2_s_is_ridden_through_with_zero_velocity_and_the_run_completes(
    robot,
):
    before = _children()
    with SimServiceProcess("dia10_left") as proc:
        timer = None
        try:
            with RemoteRobot(proc.url, robot) as remote:  # loss_timeout 0.5 s (default)
                reference = _target(robot, remote.read_state().q)
                rec = _Recorder(remote)
                log = SimpleNamespace(incidents=[])

                def on_cycle(cycle):
                    nonlocal timer
                    if cycle.k == 100:
                        timer = _silence(proc, 0.2)

                stats = run_remote_loop(
                    remote,
                    KinematicController(robot),
                    reference,
                    1.5,
                    on_cycle=on_cycle,
                    safety_log=log,
                )
        finally:
            if timer is not None:
                timer.join()
            os.kill(proc.pid, signal.SIGCONT)
    assert _children() <= before  # the service was reaped
    # held: every cycle whose state was late commanded u = 0 (one read, one send per cycle,
    # and one more pair after the loop, the final u = 0)
    assert len(rec.reads) == len(rec.sends) == stats.cycles + 1
    late = [s.age_s > 0.010 for s, _ in rec.reads]
    assert sum(late[:-1]) == stats.hold_cycles > 0
    assert all(np.all(u == 0.0) for u, is_late in zip(rec.sends, late, strict=True) if is_late)
    # nothing new reached the robot: its first tick after the silence applied u = 0 or one of
    # the last commands sent before it (still in the socket when the service froze, they
    # arrive on SIGCONT for a state it has not left: fresh by its own seqno check)
    first_hold = late.index(True)
    first_after = next(i for i in range(first_hold, len(late)) if not late[i])
    before = [np.zeros(robot.nv), *rec.sends[max(first_hold - 10, 0) : first_hold]]
    assert any(np.array_equal(rec.reads[first_after][1], u) for u in before)
    # resumed and completed: the controller ran again and regulated to the target
    assert not all(late[first_after:])
    assert stats.holds >= 1 and 0.2 <= stats.longest_gap_s < 0.5
    assert stats.last.position_error_norm < 1e-3
    gaps = [i for i in stats.incidents if i.kind == "state_gap"]
    assert gaps and list(log.incidents) == list(stats.incidents)
    assert any("no new robot_state for" in i.message and "resumed" in i.message for i in gaps)


def test_service_silent_for_1_s_halts_cleanly_with_service_lost_naming_the_gap(robot):
    before = _children()
    with SimServiceProcess("dia10_left") as proc:
        timer = None
        try:
            remote = RemoteRobot(proc.url, robot)
            reference = _target(robot, remote.read_state().q)
            log = SimpleNamespace(incidents=[])

            def on_cycle(cycle):
                nonlocal timer
                if cycle.k == 50:
                    timer = _silence(proc, 1.0)

            with pytest.raises(ServiceLostError, match=r"longest gap \d+ ms") as err:
                run_remote_loop(
                    remote,
                    KinematicController(robot),
                    reference,
                    10.0,
                    on_cycle=on_cycle,
                    safety_log=log,
                )
            assert "loss_timeout 500 ms" in str(err.value)
            assert 0.5 <= err.value.longest_gap_s < 1.0  # halted before the service came back
            assert log.incidents[-1].kind == "service_lost"
            timer.join()
            assert remote.command_mode == "halt"  # the halt reached the robot once it woke up
            remote.close()
        finally:
            if timer is not None:
                timer.join()
            os.kill(proc.pid, signal.SIGCONT)
    assert _children() <= before


def test_killed_service_halts_the_client_within_one_loss_timeout_and_reconnect_is_explicit(
    robot,
):
    before = _children()
    proc = SimServiceProcess("dia10_left")
    try:
        remote = RemoteRobot(proc.url, robot)
        reference = _target(robot, remote.read_state().q)
        killed_at = []

        def on_cycle(cycle):
            if cycle.k == 50:
                proc.kill()
                killed_at.append(time.perf_counter())

        with pytest.raises(ServiceLostError):
            run_remote_loop(remote, KinematicController(robot), reference, 5.0, on_cycle=on_cycle)
        assert killed_at and time.perf_counter() - killed_at[0] <= remote.loss_timeout
        assert not proc.alive()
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
    assert _children() <= before


def test_robot_info_kinematic_chain_gives_the_models_end_effector_pose_through_robot_util(
    robot, service
):
    rox = pytest.importorskip("general_robotics_toolbox")
    from RobotRaconteurCompanion.Util.RobotUtil import RobotUtil

    with RemoteRobot(service.url, robot) as remote:
        info = remote._client.robot_info  # as any client of the standard interface gets it
        chain = RobotUtil(remote._node, remote._client).robot_info_to_rox_robot(info, 0)
    assert list(chain.joint_names) == robot.joint_names
    data = robot.model.createData()
    ee = robot.frame_id(robot.ee_frame)
    rng = np.random.default_rng(16)
    for _ in range(25):
        q = rng.uniform(robot.lower, robot.upper)
        pin.framesForwardKinematics(robot.model, data, q)
        T = rox.fwdkin(chain, q)
        np.testing.assert_allclose(T.p, data.oMf[ee].translation, atol=1e-12)
        np.testing.assert_allclose(T.R, data.oMf[ee].rotation, atol=1e-12)


def test_service_reports_its_tick_count_and_tick_gaps_on_a_clean_exit(robot):
    with SimServiceProcess("dia10_left") as proc:
        with RemoteRobot(proc.url, robot) as remote:
            s0 = remote.read_state().seqno
            while remote.read_state().seqno < s0 + 50:
                time.sleep(0.002)
    stats = proc.stats
    assert stats is not None and stats["ticks"] >= s0 + 50
    gaps = GapHistogram.from_dict(stats["tick_gaps"])
    assert gaps.count == stats["ticks"] - 1  # one gap between each pair of ticks
    assert stats["late_ticks"] <= gaps.at_least(3.0)  # a late tick is > 1 period behind
    assert gaps.longest_s > 0 and stats["scheduling"]


def test_the_client_converts_only_the_new_states_it_reads(robot, service, monkeypatch):
    # Robot Raconteur's own wire callback converted every state the robot sent (500/s, on
    # its threads, with the GIL); the client's wire converts a state when it is read and new
    from RobotRaconteur import RobotRaconteurPythonUtil as RRU

    conversions = []
    original = RRU.UnpackMessageElement

    def counting(*args, **kwargs):
        conversions.append(1)
        return original(*args, **kwargs)

    monkeypatch.setattr(RRU, "UnpackMessageElement", counting)
    with RemoteRobot(service.url, robot) as remote:
        first = remote.read_state().seqno
        conversions.clear()
        reads, last = 0, first
        while last < first + 50:  # the robot ticks on; read every 0.1 s (≈ 50 ticks)
            time.sleep(0.1)
            last = remote.read_state().seqno
            reads += 1
        idle = len(conversions)
        conversions.clear()
        seen = set()
        for _ in range(200):  # read far faster than the robot ticks
            seen.add(remote.read_state().seqno)
    # the robot sent last - first ≥ 50 states: at most one conversion per read, not per state
    assert idle <= reads < last - first
    assert len(conversions) <= len(seen)  # one per new state, none for a state already read


def test_a_service_started_by_a_process_that_dies_stops_serving():
    code = (
        "import os\n"
        "from hrica.rr import SimServiceProcess\n"
        "s = SimServiceProcess('dia10_left', realtime=False)\n"
        "print(s.pid, flush=True)\n"
        "os._exit(0)\n"  # no clean-up: as if killed
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env=env, timeout=120, check=True)  # fmt: skip
    pid = int(out.stdout.split()[0])

    def serving() -> bool:
        try:
            return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[
                0
            ] != "Z"
        except OSError:
            return False

    guard = time.perf_counter() + 30.0  # only against a hang: it checks every 0.2 s
    while serving() and time.perf_counter() < guard:
        time.sleep(0.05)
    if serving():
        os.kill(pid, signal.SIGKILL)
    assert not serving()


def test_gap_histogram_counts_each_gap_in_its_bin_and_keeps_the_longest():
    h = GapHistogram()
    for gap in (0.0, 0.002, 0.0029, 0.003, 0.012, 0.75):
        h.add(gap)
    assert h.counts == [3, 1, 0, 1, 0, 0, 0, 0, 1]
    assert h.longest_s == 0.75 and h.count == 6
    assert h.at_least(10.0) == 2
    back = GapHistogram.from_dict(json.loads(json.dumps(h.as_dict())))
    assert back.counts == h.counts and back.longest_s == pytest.approx(0.75)
    assert "longest 750.0 ms" in h.format()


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
