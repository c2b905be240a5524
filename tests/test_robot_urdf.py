"""Any robot from its URDF: every fixed-base arm of example-robot-data by path, bad URDFs."""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica.robots.cli import describe, format_description, parse_locks
from hrica.robots.example_robot_data import example_robot_data_share

ROBOTS = example_robot_data_share() / "example-robot-data" / "robots"

#: Every fixed-base manipulator arm of example-robot-data, with what it needs to load.
ARMS = {
    "panda_description/urdf/panda.urdf": dict(locked_joints={"panda_finger_joint1": 0.02}),
    "panda_description/urdf/panda_collision.urdf": dict(
        locked_joints={"panda_finger_joint1": 0.02}
    ),
    "ur_description/urdf/ur3_robot.urdf": {},
    "ur_description/urdf/ur5_robot.urdf": dict(srdf=ROBOTS / "ur_description/srdf/ur5.srdf"),
    "ur_description/urdf/ur10_robot.urdf": {},
    "ur_description/urdf/ur3_joint_limited_robot.urdf": {},
    "ur_description/urdf/ur5_joint_limited_robot.urdf": {},
    "ur_description/urdf/ur10_joint_limited_robot.urdf": {},
    "ur_description/urdf/ur3_gripper.urdf": {},
    "ur_description/urdf/ur5_gripper.urdf": {},
    "kinova_description/robots/kinova.urdf": {},
    "xarm_description/urdf/xarm7.urdf": {},
    "z1_description/urdf/z1.urdf": {},
    "so_arm_description/urdf/so100.urdf": {},
    "so_arm_description/urdf/so101.urdf": {},
    "talos_data/robots/talos_left_arm.urdf": dict(
        locked_joints={"gripper_left_joint": 0.0}, ee_frame="arm_left_7_link"
    ),
    "finger_edu_description/robots/finger_edu.urdf": {},
}


@pytest.fixture(scope="module", params=sorted(ARMS))
def arm(request) -> hrica.Robot:
    return hrica.load_robot(ROBOTS / request.param, **ARMS[request.param])


def test_every_arm_loads_by_path_with_primitive_collision_shapes_only(arm):
    assert arm.nq == arm.nv >= 3
    shapes = [go.geometry for go in arm.collision_model.geometryObjects]
    assert not any(isinstance(s, coal.BVHModelBase) for s in shapes)
    assert arm.model.existFrame(arm.ee_frame)
    assert np.all(arm.lower <= arm.q_home) and np.all(arm.q_home <= arm.upper)
    assert np.all(arm.velocity_limit > 0)
    state = hrica.RobotState(arm, arm.random_configuration(np.random.default_rng(0)))
    caps = state.capsules()
    assert caps and all(np.isfinite(c.a).all() and c.radius > 0 for c in caps)
    assert "collision pairs" in format_description(describe(arm))


def test_every_fitted_capsule_holds_the_mesh_hull(arm):
    # the capsule is convex and contains every vertex, so it contains the hull: volume ≥ hull
    for fit in arm.capsule_fits:
        assert fit.radius > 0 and fit.length > 0
        expect = np.pi * fit.radius**2 * fit.length + 4 / 3 * np.pi * fit.radius**3
        assert fit.volume == pytest.approx(expect, rel=1e-12)
        assert fit.volume_ratio >= 1.0 - 1e-9


def test_fitted_capsule_encloses_every_vertex_of_a_mesh_read_independently():
    # vertices read by Pinocchio's own URDF parser (not ours), placed in the link frame
    urdf = ROBOTS / "xarm_description/urdf/xarm7.urdf"
    robot = hrica.load_robot(urdf)
    _, col, _ = pin.buildModelsFromUrdf(str(urdf), package_dirs=[str(example_robot_data_share())])
    fitted = {go.name: go for go in robot.collision_model.geometryObjects}
    checked = 0
    for mesh_obj in col.geometryObjects:
        v = np.asarray(mesh_obj.geometry.vertices())
        v = v @ mesh_obj.placement.rotation.T + mesh_obj.placement.translation
        cap = fitted[mesh_obj.name]
        M, c = cap.placement, cap.geometry
        a = M.translation - c.halfLength * M.rotation[:, 2]
        b = M.translation + c.halfLength * M.rotation[:, 2]
        t = np.clip((v - a) @ (b - a) / max((b - a) @ (b - a), 1e-12), 0, 1)
        assert np.linalg.norm(v - (a + t[:, None] * (b - a)), axis=1).max() <= c.radius + 1e-9
        checked += 1
    assert checked == len(robot.capsule_fits) == 8


def test_named_robot_is_the_same_model_as_its_urdf_loaded_by_path():
    named = hrica.load_robot("ur5")
    by_path = hrica.load_robot(
        ROBOTS / "ur_description/urdf/ur5_robot.urdf",
        srdf=ROBOTS / "ur_description/srdf/ur5.srdf",
        home=named.q_home,
    )
    assert by_path.collision_pairs == named.collision_pairs
    for a, b in zip(
        named.collision_model.geometryObjects, by_path.collision_model.geometryObjects, strict=True
    ):
        assert a.name == b.name
        assert np.array_equal(a.placement.homogeneous, b.placement.homogeneous)
        assert type(a.geometry) is type(b.geometry)
        assert getattr(a.geometry, "radius", 0) == getattr(b.geometry, "radius", 0)


def test_srdf_removes_exactly_its_disabled_pairs():
    urdf = ROBOTS / "ur_description/urdf/ur5_robot.urdf"
    srdf = ROBOTS / "ur_description/srdf/ur5.srdf"
    full = hrica.load_robot(urdf)
    filtered = hrica.load_robot(urdf, srdf=srdf)
    names = [go.name for go in full.collision_model.geometryObjects]
    link_of = {go.name: full.model.frames[go.parentFrame].name for go in
               full.collision_model.geometryObjects}  # fmt: skip
    disabled = {
        frozenset((d.get("link1"), d.get("link2")))
        for d in ET.parse(srdf).getroot().iter("disable_collisions")
    }
    expect = {
        (a, b) for a, b in full.collision_pairs
        if frozenset((link_of[names[a]], link_of[names[b]])) not in disabled
    }  # fmt: skip
    assert set(filtered.collision_pairs) == expect
    assert len(filtered.collision_pairs) < len(full.collision_pairs)


def test_continuous_joints_become_revolute_over_two_turns():
    robot = hrica.load_robot(ROBOTS / "kinova_description/robots/kinova.urdf")
    src = ET.parse(ROBOTS / "kinova_description/robots/kinova.urdf").getroot()
    continuous = [j.get("name") for j in src.iter("joint") if j.get("type") == "continuous"]
    assert len(continuous) == 3
    for name in continuous:
        i = robot.model.idx_qs[robot.model.getJointId(name)]
        assert robot.lower[i] == -2 * np.pi and robot.upper[i] == 2 * np.pi
        assert any(name in n and "continuous" in n for n in robot.notes)


def test_mimic_joint_follows_its_locked_master():
    urdf = ROBOTS / "panda_description/urdf/panda_collision.urdf"
    robot = hrica.load_robot(urdf, locked_joints={"panda_finger_joint1": 0.03})
    assert robot.nq == 7
    assert any("panda_finger_joint2" in n and "0.03" in n for n in robot.notes)
    with pytest.raises(hrica.ModelLoadError, match=r"mimics 'panda_finger_joint1'.*locked_joints"):
        hrica.load_robot(urdf)


# ------------------------------------------------------------------ malformed URDFs
_STL = """solid t
facet normal 0 0 1
outer loop
vertex 0 0 0
vertex 0.05 0 0
vertex 0 0.05 0.2
endloop
endfacet
facet normal 0 0 1
outer loop
vertex 0 0 0
vertex 0 0.05 0.2
vertex 0.05 0.05 0.1
endloop
endfacet
endsolid t
"""


def _arm(
    mesh: str = "meshes/link.stl",
    joint2: str = '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>'
    '<origin xyz="0 0 0.3"/><axis xyz="0 1 0"/>'
    '<limit lower="-2" upper="2" velocity="1.5" effort="1"/></joint>',
    extra: str = "",
) -> str:
    return f"""<?xml version="1.0"?>
<robot name="toy">
  <link name="base"><collision><geometry><box size="0.2 0.2 0.1"/></geometry></collision></link>
  <link name="l1"><collision><geometry><mesh filename="{mesh}"/></geometry></collision></link>
  <link name="l2"><collision><origin xyz="0 0 0.1"/>
    <geometry><cylinder radius="0.04" length="0.2"/></geometry></collision></link>
  <link name="tool"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="2" effort="1"/></joint>
  {joint2}
  <joint name="j3" type="fixed"><parent link="l2"/><child link="tool"/>
    <origin xyz="0 0 0.2"/></joint>
  {extra}
</robot>
"""


@pytest.fixture
def toy(tmp_path) -> Path:
    (tmp_path / "toy_pkg" / "meshes").mkdir(parents=True)
    (tmp_path / "toy_pkg" / "meshes" / "link.stl").write_text(_STL)
    return tmp_path / "toy_pkg"


def _write(folder: Path, text: str) -> Path:
    p = folder / "toy.urdf"
    p.write_text(text)
    return p


def test_toy_arm_keeps_box_and_cylinder_and_fits_its_mesh(toy):
    robot = hrica.load_robot(_write(toy, _arm()))
    kinds = [type(go.geometry).__name__ for go in robot.collision_model.geometryObjects]
    assert kinds == ["Box", "Capsule", "Cylinder"]
    assert robot.ee_frame == "tool" and robot.nq == 2
    (fit,) = robot.capsule_fits
    assert fit.vertices >= 4 and fit.volume_ratio > 1


def test_package_uri_is_resolved_from_package_dirs_and_from_the_urdf_folder(toy):
    (toy / "urdf").mkdir()
    urdf = toy / "urdf" / "toy.urdf"
    urdf.write_text(_arm(mesh="package://toy_pkg/meshes/link.stl"))
    assert hrica.load_robot(urdf).nq == 2  # toy_pkg is an ancestor of the URDF
    elsewhere = toy.parent / "elsewhere.urdf"
    elsewhere.write_text(_arm(mesh="package://toy_pkg/meshes/link.stl"))
    with pytest.raises(hrica.ModelLoadError, match="package_dirs"):
        hrica.load_robot(elsewhere)
    assert hrica.load_robot(elsewhere, package_dirs=[toy.parent]).nq == 2


def test_missing_collision_mesh_is_a_model_load_error_naming_it(toy):
    with pytest.raises(
        hrica.ModelLoadError, match=r"collision mesh 'meshes/nope.stl' of link 'l1'"
    ):
        hrica.load_robot(_write(toy, _arm(mesh="meshes/nope.stl")))


@pytest.mark.parametrize(
    ("joint2", "message"),
    [
        ('<joint name="j2" type="screw"><parent link="l1"/><child link="l2"/></joint>',
         "type 'screw'; valid: revolute"),
        ('<joint name="j2" type="floating"><parent link="l1"/><child link="l2"/></joint>',
         "fixed-base"),
        ('<joint name="j2" type="revolute"><parent link="nope"/><child link="l2"/>'
         '<limit lower="-1" upper="1" velocity="1"/></joint>', "parent link 'nope'"),
        ('<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/></joint>',
         r"position range \[0.0, 0.0\]"),
        ('<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>'
         '<limit lower="-1" upper="1"/></joint>', "velocity limit None"),
        ('<joint name="j2" type="prismatic"><parent link="l1"/><child link="l2"/>'
         '<limit lower="1" upper="-1" velocity="1"/></joint>', "lower < upper"),
        ('<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>'
         '<limit lower="a" upper="1" velocity="1"/></joint>', "not a number"),
        ('<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/>'
         '<limit lower="-1" upper="1" velocity="1"/><mimic joint="j1"/></joint>', "mimics 'j1'"),
    ],
)  # fmt: skip
def test_bad_joint_is_a_model_load_error_saying_what_is_valid(toy, joint2, message):
    with pytest.raises(hrica.ModelLoadError, match=message):
        hrica.load_robot(_write(toy, _arm(joint2=joint2)))


def test_bad_joint_can_be_locked_instead(toy):
    j2 = '<joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/></joint>'
    robot = hrica.load_robot(_write(toy, _arm(joint2=j2)), locked_joints={"j2": 0.0})
    assert robot.nq == 1


def test_no_end_effector_frame_is_our_error(toy):
    branch = (
        '<link name="l3"><collision><geometry><sphere radius="0.05"/></geometry></collision>'
        '</link><joint name="j4" type="revolute"><parent link="l1"/><child link="l3"/>'
        '<axis xyz="1 0 0"/><limit lower="-1" upper="1" velocity="1"/></joint>'
    )
    path = _write(toy, _arm(extra=branch))
    with pytest.raises(hrica.ModelLoadError, match=r"branch into 2 tips.*ee_frame="):
        hrica.load_robot(path)
    assert hrica.load_robot(path, ee_frame="tool").nq == 3
    with pytest.raises(hrica.InvalidFrameError, match=r"'flange'.*valid frames"):
        hrica.load_robot(_write(toy, _arm()), ee_frame="flange")


def test_not_a_urdf_and_other_bad_inputs_are_our_errors(toy):
    with pytest.raises(hrica.ModelLoadError, match="not well-formed"):
        hrica.load_robot(_write(toy, "<robot><link name='a'>"))
    with pytest.raises(hrica.ModelLoadError, match="root element is <sdf>"):
        hrica.load_robot(_write(toy, "<sdf/>"))
    with pytest.raises(hrica.UnknownRobotError, match=r"absent\.urdf'; available robots: .*path"):
        hrica.load_robot(toy / "absent.urdf")
    with pytest.raises(hrica.ModelLoadError, match="no such URDF"):
        hrica.robots.load_urdf(toy / "absent.urdf")
    no_collision = re.sub(r"<collision>.*?</collision>", "", _arm(), flags=re.S)
    with pytest.raises(hrica.ModelLoadError, match="no <collision> geometry"):
        hrica.load_robot(_write(toy, no_collision))
    path = _write(toy, _arm())
    with pytest.raises(hrica.ConfigurationError, match=r"\['j9'\], not joints"):
        hrica.load_robot(path, locked_joints={"j9": 0.0})
    with pytest.raises(hrica.ConfigurationError, match="outside the joint limits"):
        hrica.load_robot(path, home=[0.0, 2.5])
    with pytest.raises(hrica.ConfigurationError, match="2 entries"):
        hrica.load_robot(path, home=[0.0])
    with pytest.raises(hrica.ConfigurationError, match="apply to a URDF path"):
        hrica.load_robot("ur5", locked_joints={"x": 0.0})


def test_lock_option_parsing():
    assert parse_locks(["a=0.5", "b=-1"]) == {"a": 0.5, "b": -1.0}
    with pytest.raises(hrica.ConfigurationError, match="NAME=VALUE"):
        parse_locks(["a:0.5"])


def test_hrica_robot_command_prints_joints_capsules_and_pairs(toy, capsys, tmp_path):
    from hrica.cli import main

    out_json = tmp_path / "robot.json"
    assert main(["robot", str(_write(toy, _arm())), "--json", str(out_json)]) == 0
    text = capsys.readouterr().out
    assert "j1" in text and "Capsule" in text and "collision pairs: 3" in text

    doc = json.loads(out_json.read_text())
    assert doc["collision"][1]["volume_over_hull"] > 1
    assert main(["robot", str(toy / "absent.urdf")]) == 2


def test_view_overlays_the_visual_meshes_and_the_fitted_capsules(toy):
    from hrica.robots.cli import show_fit

    robot = hrica.load_robot(_write(toy, _arm()))
    with show_fit(robot) as view:
        assert "fit_capsules/geom" in view.drawn_paths()
        assert len(view.visual_paths) == len(robot.visual_model.geometryObjects)


def test_a_robot_description_file_carries_the_options_wherever_a_name_goes(tmp_path):
    desc = tmp_path / "ur5.json"
    desc.write_text(json.dumps({
        "urdf": str(ROBOTS / "ur_description/urdf/ur5_robot.urdf"),
        "srdf": str(ROBOTS / "ur_description/srdf/ur5.srdf"),
        "home": [0.0, -1.2, 1.6, -1.9, -1.5708, 0.0], "name": "my_ur5",
    }))  # fmt: skip
    robot = hrica.load_robot(desc)
    named = hrica.load_robot("ur5")
    assert robot.name == "my_ur5" and robot.collision_pairs == named.collision_pairs
    np.testing.assert_array_equal(robot.q_home, named.q_home)
    from hrica.experiments import ExperimentConfig, run_experiment

    result = run_experiment(ExperimentConfig(robot=str(desc), human=False, duration_s=0.02))
    assert result.metrics["nonfinite_commands"] == 0
    desc.write_text(json.dumps({"urdf": "x.urdf", "colour": "red"}))
    with pytest.raises(hrica.ModelLoadError, match=r"unknown keys \['colour'\]"):
        hrica.load_robot(desc)
