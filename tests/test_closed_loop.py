"""Closed-loop behaviour of the kinematic controller on the simulated robot (eq 1)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica.control import KinematicController, quaternion_from_rotation
from hrica.experiments import ExperimentConfig, experiment_reference, run_experiment
from hrica.references import ConstantPose, ReferenceSample
from hrica.sim import SimulatedRobot

DT = 1 / 500


def _run(robot, reference, q0, seconds, controller=None, sigma_fn=None):
    sim = SimulatedRobot(robot, q0, DT)
    state = hrica.RobotState(robot, q0)
    ctrl = controller or KinematicController(robot)
    out = []
    for k in range(int(seconds / DT)):
        state.update(sim.q)
        sigma = None if sigma_fn is None else sigma_fn(state)
        res = ctrl.step(state, reference.sample(k * DT), sigma)
        out.append((sim.q, res))
        sim.step(res.u)
    return out


def test_position_error_decays_exponentially_at_rate_kp(dia10_left):
    q0 = dia10_left.q_home
    state = hrica.RobotState(dia10_left, q0)
    ref = ConstantPose(state.ee_position + np.array([0.003, -0.002, 0.002]))
    out = _run(dia10_left, ref, q0, 0.1)
    e = np.array([r.position_error_norm for _, r in out])
    assert all(r.scale == 1.0 for _, r in out)  # no saturation: the linear regime
    k = np.arange(5, 40)
    slope = np.polyfit(k * DT, np.log(e[k]), 1)[0]
    # the explicit Euler step of ė = −K_p e multiplies e by (1 − K_p dt) per cycle
    expected = np.log(1 - 70 * DT) / DT
    assert slope == pytest.approx(expected, rel=0.02)
    assert abs(expected + 70) / 70 < 0.08  # → −K_p as dt → 0


@pytest.mark.parametrize(
    ("axis", "angle_deg"),
    [((1, 0, 0), 170.0), ((0, 1, 0), 40.0), ((0, 0, 1), 40.0), ((1, 1, 1), 60.0)],
)
def test_orientation_converges_from_large_errors_about_every_axis(dia10_left, axis, angle_deg):
    axis = np.array(axis, float) / np.linalg.norm(axis)
    Rd = pin.exp3(axis * np.deg2rad(angle_deg))
    state = hrica.RobotState(dia10_left)
    ref = ConstantPose(state.ee_position, Rd)
    out = _run(dia10_left, ref, dia10_left.q_home, 3.0)
    eo = np.array([r.orientation_error_norm for _, r in out])
    assert eo[0] == pytest.approx(np.sin(np.deg2rad(angle_deg) / 2), rel=1e-6)
    assert eo[-1] < 1e-4
    assert out[-1][1].position_error_norm < 1e-4
    assert np.all(np.diff(eo) <= 1e-9)  # monotone: the short way round


class _SpinningReference:
    """A reference that keeps turning about the tool axis: it drives joint T into its limit."""

    def __init__(self, p, rate):
        self.p, self.rate = p, rate

    def sample(self, t):
        R = pin.exp3(np.array([self.rate * t, 0.0, 0.0]))
        return ReferenceSample(self.p, np.zeros(3), quaternion_from_rotation(R),
                               np.array([self.rate, 0.0, 0.0]))  # fmt: skip


def test_joints_stay_inside_limit_margins_when_driven_toward_a_limit(dia10_left):
    state = hrica.RobotState(dia10_left)
    ctrl = KinematicController(dia10_left)
    out = _run(dia10_left, _SpinningReference(state.ee_position, 1.0), dia10_left.q_home, 8.0, ctrl)
    q = np.array([qq for qq, _ in out])
    u = np.array([r.u for _, r in out])
    lo, hi = dia10_left.lower + ctrl.limit_margin, dia10_left.upper - ctrl.limit_margin
    assert np.all(q >= lo - 1e-9) and np.all(q <= hi + 1e-9)
    assert np.isfinite(u).all()
    assert np.all(np.abs(u) <= dia10_left.velocity_limit * (1 + 1e-9))
    # the run really reached a limit region: some joint came within 0.1 rad of its bound
    assert np.min(np.minimum(q - lo, hi - q)) < 0.1


def test_null_space_joint_centring_moves_joints_without_moving_the_end_effector(dia10_left):
    mid = (dia10_left.lower + dia10_left.upper) / 2
    state = hrica.RobotState(dia10_left)
    ref = ConstantPose(state.ee_position, state.ee_rotation)
    ctrl = KinematicController(dia10_left, alpha=-1.0)
    # σ = ∇g with g = ½‖θ − θ*‖²; α < 0 descends g, i.e. centres the joints
    out = _run(dia10_left, ref, dia10_left.q_home, 2.0, ctrl, lambda s: s.q - mid)
    d0 = np.linalg.norm(out[0][0] - mid)
    d1 = np.linalg.norm(out[-1][0] - mid)
    assert d1 < d0 - 0.01
    assert max(r.position_error_norm for _, r in out) < 1e-4


def test_waypoint_tracking_error_is_small_between_corners(dia10_left):
    result = run_experiment(
        ExperimentConfig(number=2, duration_s=13.0, human=False, avoidance=False), progress=False
    )
    e = np.linalg.norm(result.log.e_p, axis=1)
    assert e.max() < 5e-3
    assert result.metrics["nonfinite_commands"] == 0
    assert result.metrics["joint_speed_ratio_max"] <= 1 + 1e-9
    ref = experiment_reference(2, dia10_left)
    assert ref.sample(0.0).p_d == pytest.approx(ref.waypoints[0])


def test_experiment_1_regulates_to_p0_from_a_nearby_start():
    result = run_experiment(
        ExperimentConfig(number=1, duration_s=3.0, human=False, avoidance=False), progress=False
    )
    m = result.metrics
    assert m["position_error_max_m"] > 0.02  # it did start away from p0
    assert m["position_error_final_m"] < 1e-6
    assert m["orientation_error_final"] < 1e-6
    assert m["nonfinite_commands"] == 0
    doc = result.to_json_dict()
    assert doc["experiment"] == 1 and doc["robot"] == "dia10_left" and doc["human"] is False
    assert doc["control_rate_hz"] == 500
