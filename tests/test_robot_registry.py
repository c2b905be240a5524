"""load_robot / available_robots and the example-robot-data arms."""

from __future__ import annotations

import coal
import pytest

import hrica
from hrica.robots.example_robot_data import example_robot_data_share


def test_available_robots_lists_dia10_variants_and_example_robot_data_arms():
    names = hrica.available_robots()
    assert {"dia10", "dia10_left", "panda", "ur5"} <= set(names)


def test_unknown_robot_error_lists_valid_names():
    with pytest.raises(hrica.UnknownRobotError) as info:
        hrica.load_robot("r2d2")
    assert "r2d2" in str(info.value)
    for name in hrica.available_robots():
        assert name in str(info.value)
    assert isinstance(info.value, hrica.HricaError)


def test_invalid_ee_frame_error_lists_frames():
    with pytest.raises(hrica.InvalidFrameError) as info:
        hrica.load_robot("panda", ee_frame="nope")
    assert "panda_hand_tcp" in str(info.value)


def test_example_robot_data_is_found_through_the_installed_distribution():
    share = example_robot_data_share()
    assert (share / "example-robot-data" / "package.xml").is_file()


def test_panda_capsules_merge_cylinders_with_their_end_spheres(panda):
    shapes = [g.geometry for g in panda.collision_model.geometryObjects]
    assert panda.nq == 7  # fingers locked
    assert sum(isinstance(s, coal.Capsule) for s in shapes) == 13
    assert not any(isinstance(s, coal.Cylinder) for s in shapes)


@pytest.mark.parametrize("name", ["ur3", "ur5", "ur10"])
def test_mesh_robots_get_enclosing_capsules_instead_of_meshes(name):
    robot = hrica.load_robot(name)
    assert robot.nq == 6
    shapes = [g.geometry for g in robot.collision_model.geometryObjects]
    assert not any(isinstance(s, coal.BVHModelBase) for s in shapes)


def test_mesh_capsule_encloses_every_mesh_vertex():
    import numpy as np
    import pinocchio as pin

    from hrica.robots import mesh_to_capsules
    from hrica.robots.registry import _ERD

    share = example_robot_data_share()
    urdf = share / "example-robot-data" / "robots" / _ERD["ur5"].urdf
    _, col, _ = pin.buildModelsFromUrdf(str(urdf), package_dirs=[str(share)])
    caps = mesh_to_capsules(col)[0]
    for mesh_obj, cap_obj in zip(col.geometryObjects, caps.geometryObjects, strict=True):
        if not isinstance(mesh_obj.geometry, coal.BVHModelBase):
            continue
        v = np.asarray(mesh_obj.geometry.vertices())
        v = (mesh_obj.placement.rotation @ v.T).T + mesh_obj.placement.translation
        c = cap_obj.geometry
        M = cap_obj.placement
        a = M.translation - c.halfLength * M.rotation[:, 2]
        b = M.translation + c.halfLength * M.rotation[:, 2]
        t = np.clip((v - a) @ (b - a) / max((b - a) @ (b - a), 1e-12), 0, 1)
        d = np.linalg.norm(v - (a + t[:, None] * (b - a)), axis=1)
        assert d.max() <= c.radius + 1e-9
