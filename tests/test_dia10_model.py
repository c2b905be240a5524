"""The DIA10 model: geometry from the note, frames, the paper's p0, collision setup."""

from __future__ import annotations

from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica.robots import DIA10_P0_CONFIGURATION, Dia10Geometry, dia10_srdf, dia10_urdf

ROOT = Path(__file__).resolve().parents[1]


def _fk(robot: hrica.Robot, q: np.ndarray, frame: str) -> pin.SE3:
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    return data.oMf[robot.frame_id(frame)]


def test_committed_urdf_and_srdf_match_the_generator():
    assert (ROOT / "robots/dia10/dia10.urdf").read_text() == dia10_urdf()
    assert (ROOT / "robots/dia10/dia10.srdf").read_text() == dia10_srdf()


def test_full_model_has_fifteen_axes_named_as_the_paper(dia10):
    names = ["waist"] + [f"{s}_{j}" for s in ("left", "right") for j in "slerbt" if False]
    expected = ["waist"] + [f"left_{j}" for j in "s l e u r b t".split()]
    expected += [f"right_{j}" for j in "s l e u r b t".split()]
    assert dia10.joint_names == expected
    assert dia10.nq == 15
    del names


def test_left_arm_model_is_waist_plus_left_arm(dia10_left):
    assert dia10_left.joint_names == ["waist"] + [f"left_{j}" for j in "s l e u r b t".split()]
    assert dia10_left.nq == 8


def test_left_flange_at_zero_configuration_is_where_the_note_says(dia10):
    M = _fk(dia10, np.zeros(15), "left_flange")
    np.testing.assert_allclose(M.translation, [0.100, 1.140, 1.200], atol=1e-12)
    np.testing.assert_allclose(_fk(dia10, np.zeros(15), "right_flange").translation,
                               [0.100, -1.140, 1.200], atol=1e-12)  # fmt: skip


def test_joint_axes_and_points_match_the_note(dia10):
    data = dia10.model.createData()
    pin.forwardKinematics(dia10.model, data, np.zeros(15))
    axes = {"s": (0, 1, 0), "l": (0, 0, -1), "e": (0, 1, 0), "u": (0, 0, 1),
            "r": (0, -1, 0), "b": (0, 0, 1), "t": (0, -1, 0)}  # fmt: skip
    points = {"s": 0.265, "l": 0.265, "e": 0.625, "u": 0.625, "r": 0.985, "b": 0.985, "t": 1.140}
    for j, ax in axes.items():
        jid = dia10.model.getJointId(f"left_{j}")
        M = data.oMi[jid]
        np.testing.assert_allclose(M.translation, [0.1, points[j], 1.2], atol=1e-12)
        # revolute joints rotate about their local axis; compare with the note's world axis
        jm = dia10.model.joints[jid]
        local = {"JointModelRX": [1, 0, 0], "JointModelRY": [0, 1, 0], "JointModelRZ": [0, 0, 1]}
        if jm.shortname() in local:
            a = M.rotation @ np.array(local[jm.shortname()], float)
        else:
            a = M.rotation @ np.asarray(jm.extract().axis)
        np.testing.assert_allclose(a, ax, atol=1e-12)


def test_limits_match_the_note(dia10_left):
    deg = np.pi / 180
    lim = [170, 180, 110, 170, 135, 180, 110, 180]
    spd = [130, 170, 170, 170, 170, 200, 200, 400]
    np.testing.assert_allclose(dia10_left.upper, np.array(lim) * deg)
    np.testing.assert_allclose(dia10_left.lower, -np.array(lim) * deg)
    np.testing.assert_allclose(dia10_left.velocity_limit, np.array(spd) * deg)


def test_paper_p0_with_identity_rotation_is_reached_with_margin(dia10_left):
    M = _fk(dia10_left, DIA10_P0_CONFIGURATION, "left_ee")
    np.testing.assert_allclose(M.translation, [0.816, 0.656, 1.337], atol=1e-6)
    np.testing.assert_allclose(M.rotation, np.eye(3), atol=1e-6)
    margin = np.minimum(DIA10_P0_CONFIGURATION - dia10_left.lower,
                        dia10_left.upper - DIA10_P0_CONFIGURATION)  # fmt: skip
    assert margin.min() > np.deg2rad(80)


def test_ee_frame_is_the_flange_with_approach_axis_as_x(dia10_left):
    q = DIA10_P0_CONFIGURATION
    ee, fl = _fk(dia10_left, q, "left_ee"), _fk(dia10_left, q, "left_flange")
    np.testing.assert_allclose(ee.translation, fl.translation, atol=1e-12)
    np.testing.assert_allclose(ee.rotation[:, 0], fl.rotation[:, 2], atol=1e-9)
    # R0 = I: the tool axis points forward, away from the robot
    np.testing.assert_allclose(fl.rotation[:, 2], [1, 0, 0], atol=1e-6)


def test_collision_model_is_capsules_with_the_note_radii(dia10):
    shapes = {g.name: g.geometry for g in dia10.collision_model.geometryObjects}
    assert all(isinstance(s, coal.Capsule) for s in shapes.values())
    radii = {n.rsplit("_", 1)[0]: s.radius for n, s in shapes.items()}
    assert radii["left_link_l"] == pytest.approx(0.12)
    assert radii["left_link_u"] == pytest.approx(0.085)
    assert radii["left_link_b"] == pytest.approx(0.075)
    assert radii["torso"] == pytest.approx(0.175)
    assert radii["base_link"] == pytest.approx(0.25)
    # Coal capsules take the full length: the upper arm is 0.36 m long
    assert 2 * shapes["left_link_l_0"].halfLength == pytest.approx(0.36)


def test_srdf_disables_adjacent_pairs_but_keeps_arm_against_torso_far_links(dia10):
    names = [g.name for g in dia10.collision_model.geometryObjects]
    pairs = {frozenset((names[a], names[b])) for a, b in dia10.collision_pairs}
    assert frozenset(("left_link_l_0", "left_link_u_0")) not in pairs  # share the elbow
    assert frozenset(("base_link_0", "torso_0")) not in pairs
    assert frozenset(("left_link_b_0", "torso_0")) in pairs  # wrist can hit the torso
    assert frozenset(("left_link_b_0", "right_link_b_0")) in pairs


def test_home_configuration_is_collision_free(dia10):
    data = dia10.model.createData()
    gdata = pin.GeometryData(dia10.collision_model)
    pin.computeDistances(dia10.model, data, dia10.collision_model, gdata, dia10.q_home)
    d = [r.min_distance for r in gdata.distanceResults]
    assert min(d) > 0.02


def test_geometry_is_a_parameter(tmp_path):
    g = Dia10Geometry(upper_arm=0.40)
    model = pin.buildModelFromXML(dia10_urdf(g))
    data = model.createData()
    pin.framesForwardKinematics(model, data, np.zeros(model.nq))
    assert data.oMf[model.getFrameId("left_flange")].translation[1] == pytest.approx(1.18)
    files = hrica.robots.write_dia10_files(tmp_path, g)
    assert all(f.exists() for f in files)


def test_right_arm_posture_is_configurable():
    r = hrica.load_robot("dia10_left", right_arm_posture=np.zeros(7))
    q = r.q_home.copy()
    q[0] = 0.0  # waist at zero: the right arm is then stretched along −y
    caps = {c.name: c for c in hrica.RobotState(r, q).capsules()}
    np.testing.assert_allclose(caps["right_link_b_0"].b, [0.1, -1.14, 1.2], atol=1e-9)
    with pytest.raises(hrica.ConfigurationError, match="7 finite angles"):
        hrica.load_robot("dia10_left", right_arm_posture=[0.0, 1.0])
