"""The full controller as the composition of its parts; the names a newcomer finds."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
from hrica.avoidance import EndEffectorRepulsion, LinkPotentialField
from hrica.control import AvoidanceController, KinematicController
from hrica.exceptions import InvalidParameterError
from hrica.obstacles import Obstacle
from hrica.references import ConstantPose


@pytest.fixture(scope="module")
def robot():
    return hrica.load_robot("dia10_left")


def _obstacles():
    head = Obstacle.from_shape(coal.Sphere(0.12), pin.SE3(np.eye(3), np.array([0.55, 0.65, 1.45])))
    cloud = Obstacle.from_points(np.random.default_rng(0).normal([1.0, 0.8, 1.3], 0.05, (400, 3)))
    return [head, cloud]


def _step(ctrl, robot, q):
    state = hrica.RobotState(robot)
    state.update(q)
    return ctrl.step(state, ConstantPose([0.816, 0.656, 1.337]).sample(0.0), _obstacles())


def _assert_same_step(a, b):
    np.testing.assert_array_equal(a.u, b.u)
    np.testing.assert_array_equal(a.field.sigma, b.field.sigma)
    np.testing.assert_array_equal(a.repulsion.f_r, b.repulsion.f_r)


def test_parts_and_the_paper_keywords_build_the_same_controller(robot):
    q = robot.q_home + 0.05
    by_name = AvoidanceController(
        robot, kp=50.0, alpha=-2e-2, k=3.0, eta_lim=0.5, v_max=0.3, b=7.0, velocity_aware=True
    )
    by_parts = AvoidanceController(
        robot,
        kinematic=KinematicController(robot, kp=50.0, alpha=-2e-2),
        field=LinkPotentialField(3.0, 0.5),
        repulsion=EndEffectorRepulsion(0.3, b=7.0, velocity_aware=True),
    )
    a, b = _step(by_name, robot, q), _step(by_parts, robot, q)
    assert np.isfinite(a.u).all() and a.min_distance < 0.5  # the fields act in this pose
    _assert_same_step(a, b)
    # and the defaults are the paper's (§VI)
    d = AvoidanceController(robot)
    assert (d.kinematic.kp, d.kinematic.ko, d.kinematic.alpha) == (70.0, 70.0, -1e-2)
    assert (d.field.k, d.field.eta_lim, d.field.distance) == (5.0, 0.6, "exact")
    assert (d.repulsion.v_max, d.repulsion.rho, d.repulsion.b) == (0.35, 0.6, 9.0)


def test_with_spheres_keeps_every_parameter_and_equals_distance_spheres(robot):
    ctrl = AvoidanceController(
        robot,
        kinematic=KinematicController(robot, kp=60.0, epsilon=0.05, limit_margin=0.03),
        field=LinkPotentialField(4.0, 0.55, 0.03, lam=3),
        repulsion=EndEffectorRepulsion(0.3, 0.5, 8.0, ee_radius=0.07, rho_bar=0.6),
        avoidance=True,
    )
    sph = ctrl.with_spheres()
    assert sph.field.distance == "spheres" and ctrl.field.distance == "exact"
    assert sph.kinematic is ctrl.kinematic  # stateless: shared
    assert sph.field is not ctrl.field and sph.repulsion is not ctrl.repulsion  # own warm starts
    assert (sph.field.k, sph.field.eta_lim, sph.field.eta_min) == (4.0, 0.55, 0.03)
    assert sph.field._kw["lam"] == 3
    r = sph.repulsion
    assert (r.v_max, r.rho, r.b, r.ee_radius, r.rho_bar) == (0.3, 0.5, 8.0, 0.07, 0.6)
    q = robot.q_home + 0.05
    by_keyword = AvoidanceController(
        robot,
        kinematic=ctrl.kinematic,
        field=LinkPotentialField(4.0, 0.55, 0.03, distance="spheres", lam=3),
        repulsion=EndEffectorRepulsion(0.3, 0.5, 8.0, ee_radius=0.07, rho_bar=0.6),
    )
    _assert_same_step(_step(sph, robot, q), _step(by_keyword, robot, q))
    plain = AvoidanceController(robot, distance="spheres")
    _assert_same_step(
        _step(AvoidanceController(robot).with_spheres(), robot, q), _step(plain, robot, q)
    )


def test_the_safety_fallback_is_the_same_controller_with_spheres(robot):
    from hrica.safety import SafetyLayer

    ctrl = AvoidanceController(
        robot,
        kinematic=KinematicController(robot, lambda_max=0.08),
        field=LinkPotentialField(eta_min=0.04),
    )
    fb = SafetyLayer(ctrl).fallback
    assert fb.field.distance == "spheres"
    assert fb.kinematic.lambda_max == 0.08 and fb.field.eta_min == 0.04  # nothing lost


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"gain": 3.0}, "unknown AvoidanceController parameters"),
        ({"kp": 3.0, "kinematic": None, "field": LinkPotentialField(), "k": 2.0}, "not both"),
        ({"field": EndEffectorRepulsion()}, "field must be a LinkPotentialField"),
    ],
)
def test_bad_composition_is_a_clear_error(robot, kwargs, match):
    with pytest.raises(InvalidParameterError, match=match):
        AvoidanceController(robot, **kwargs)


def test_a_kinematic_controller_of_another_robot_is_rejected(robot):
    panda = hrica.load_robot("panda")
    with pytest.raises(InvalidParameterError, match="joints"):
        AvoidanceController(robot, kinematic=KinematicController(panda))


def test_the_package_exports_the_controllers_references_obstacles_and_safety_layer():
    import hrica.control.avoidance
    import hrica.control.kinematic
    import hrica.safety

    assert hrica.AvoidanceController is hrica.control.avoidance.AvoidanceController
    assert hrica.KinematicController is hrica.control.kinematic.KinematicController
    assert hrica.SafetyLayer is hrica.safety.SafetyLayer
    assert hrica.Obstacle is Obstacle and hrica.ConstantPose is ConstantPose
    for name in hrica.__all__:
        assert getattr(hrica, name) is not None, name
    assert set(hrica.__all__) <= set(dir(hrica))
    with pytest.raises(AttributeError):
        _ = hrica.NoSuchThing


@pytest.mark.parametrize(
    ("old", "new", "names"),
    [
        ("hrica.controller", "hrica", ("AvoidanceController", "AvoidanceStep")),
        ("hrica.control.controller", "hrica", ("KinematicController", "ControlResult")),
        ("hrica.experiments.tasks", "hrica.scenarios.paper", ("experiment_human", "P0", "R0")),
        ("hrica.experiments.metrics", "hrica.runner.metrics", ("RunLog", "run_metrics")),
    ],
)
def test_old_import_paths_work_with_a_deprecation_warning(old, new, names, monkeypatch):
    monkeypatch.delitem(sys.modules, old, raising=False)
    with pytest.warns(DeprecationWarning, match="deprecated"):
        module = importlib.import_module(old)
    for name in names:
        assert getattr(module, name) is getattr(importlib.import_module(new), name)


def test_the_new_paths_import_without_warnings():
    code = "import hrica.control.avoidance, hrica.control.kinematic; hrica.AvoidanceController"
    root = Path(__file__).resolve().parents[1]
    run = subprocess.run(
        [sys.executable, "-W", "error", "-c", "import hrica; " + code],
        env={**os.environ, "PYTHONPATH": str(root)},
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 0, run.stderr
