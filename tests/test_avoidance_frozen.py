"""The avoidance cycle computes what it computed before the speed work of issue #15.

``tests/data/avoidance_frozen.npz`` holds the outputs of ``AvoidanceController.step`` — u, σ,
f_r, the link distances with their witness points, normals and gradients ∇η, and the
end-effector distances and witnesses — recorded with hrica at commit e7fdd3c (every pair
through Coal) on the scenes below, at recorded configurations θ_t (the scene's own closed
loop, so the warm starts see the same sequence). The test replays the same θ_t and compares
every field.

Tolerances: 1e-12 where the method is unchanged (the paper's sphere method; every scene with
:mod:`hrica.fast` off, which is the Coal path of e7fdd3c), 1e-9 (absolute and relative; σ,
which carries 1/η³ and reaches 1e6, 1e-8 relative) where the compiled path measures in closed
form what Coal measured by GJK: known primitive shapes, and the octree's cells (Coal's default
GJK tolerance leaves ≈ 1e-11 m in the recorded distances; measured here: ≤ 2e-11 m). The
closed forms are tested against Coal in ``test_avoidance_primitives.py`` and
``test_avoidance_cell_grid.py``.
Regenerate (only on purpose, with the old code): ``python tests/test_avoidance_frozen.py``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin
import pytest

import hrica
import hrica.fast
from hrica.bench.avoidance import human_cloud
from hrica.control import AvoidanceController
from hrica.obstacles import Obstacle
from hrica.references.sample import ReferenceSample

DATA = Path(__file__).parent / "data" / "avoidance_frozen.npz"
_FIELDS = (
    "u", "sigma", "f_r", "distances", "within", "points_link", "points_obstacle", "normals",
    "gradients", "ee_distances", "ee_within", "ee_points",
)  # fmt: skip


def _shape(kind: str, rng: np.random.Generator) -> coal.CollisionGeometry:
    if kind == "sphere":
        return coal.Sphere(rng.uniform(0.03, 0.12))
    if kind == "capsule":
        return coal.Capsule(rng.uniform(0.03, 0.1), rng.uniform(0.1, 0.5))
    if kind == "box":
        return coal.Box(*rng.uniform(0.05, 0.4, 3))
    if kind == "cylinder":
        return coal.Cylinder(rng.uniform(0.03, 0.1), rng.uniform(0.1, 0.4))
    return coal.Ellipsoid(*rng.uniform(0.04, 0.12, 3))


def _random_pose(centre: np.ndarray, spread: float, rng: np.random.Generator) -> pin.SE3:
    R = pin.exp3(rng.normal(size=3))
    return pin.SE3(R, centre + rng.uniform(-spread, spread, 3))


def _scenes():
    """name → (robot, controller keywords, obstacles, configurations θ_t, reference)."""
    rng = np.random.default_rng(20261217)
    panda = hrica.load_robot("panda")
    dia = hrica.load_robot("dia10_left")
    out = {}

    # the peers scene: two spheres beside the Panda's TCP, a circle in y-z
    st = hrica.RobotState(panda)
    p0 = st.ee_position
    spheres = [
        Obstacle.from_shape(
            coal.Sphere(0.05), pin.SE3(np.eye(3), p0 + np.array([0, s * 0.36, -0.15]))
        )
        for s in (1, -1)
    ]
    out["peers"] = (panda, {}, spheres, "circle")

    # known shapes around the Panda, random placements near the arm (contacts included)
    tcp = p0
    shapes = []
    for kind in ("sphere", "capsule", "box", "sphere", "capsule", "box", "cylinder", "ellipsoid"):
        M = _random_pose(tcp + np.array([0.0, 0.0, -0.2]), 0.35, rng)
        shapes.append(Obstacle.from_shape(_shape(kind, rng), M, label=kind))
    out["shapes"] = (panda, {}, shapes, "jitter")
    out["shapes_eta03"] = (panda, {"eta_lim": 0.3, "rho": 0.3}, shapes, "jitter")

    # a person as an octree in front of the DIA10 arm, exact and the paper's spheres
    cloud = human_cloud(6000, (1.35, 0.65, 0.0), rng)
    person = [Obstacle.from_points(cloud, 0.02, label="person")]
    out["octree"] = (dia, {}, person, "jitter")
    out["octree_spheres"] = (dia, {"distance": "spheres"}, person, "jitter")

    # several octrees, known shapes beside them, the velocity-aware escape
    many = [
        Obstacle.from_points(human_cloud(2000, p, rng), 0.02, velocity=rng.normal(size=3))
        for p in ((1.35, 0.65, 0.0), (0.85, 1.45, 0.0), (1.25, 1.25, 0.0))
    ]
    st = hrica.RobotState(dia)
    e = st.ee_position
    many += [
        Obstacle.from_shape(coal.Box(0.3, 0.2, 0.1), _random_pose(e, 0.2, rng), label="box"),
        Obstacle.from_shape(coal.Sphere(0.06), _random_pose(e, 0.15, rng), label="ball"),
        Obstacle.from_shape(coal.Capsule(0.05, 0.3), _random_pose(e, 0.2, rng), label="bar"),
    ]
    out["mixed"] = (dia, {"velocity_aware": True}, many, "jitter")
    return out


def _configurations(robot, mode: str, steps: int, rng: np.random.Generator) -> np.ndarray:
    if mode == "circle":
        return np.zeros((0, robot.nq))  # the closed loop makes them
    s = np.linspace(1.0, -1.0, robot.nq)
    t = np.arange(steps)[:, None]
    base = robot.q_home + 0.3 * np.sin(2 * np.pi * t / steps) * s
    return base + rng.normal(scale=0.02, size=base.shape)


def _record_step(step) -> dict[str, np.ndarray]:
    d, rep = step.field.distances, step.repulsion
    return {
        "u": step.u, "sigma": step.field.sigma, "f_r": rep.f_r, "distances": d.distances,
        "within": d.within, "points_link": d.points_link, "points_obstacle": d.points_obstacle,
        "normals": d.normals, "gradients": d.gradients, "ee_distances": rep.distances,
        "ee_within": rep.within, "ee_points": rep.points_obstacle,
    }  # fmt: skip


def _run(name, robot, kw, obstacles, mode, qs=None):
    """Outputs per step, and the configurations used (made by the closed loop if ``qs`` None)."""
    ctrl = AvoidanceController(robot, **kw)
    state = hrica.RobotState(robot)
    p0, quat = state.ee_position, state.ee_quaternion
    rng = np.random.default_rng(sum(map(ord, name)))
    if qs is None:
        qs = _configurations(robot, mode, 25, rng)
    rows, used = [], []
    q = robot.q_home.copy()
    steps = 60 if mode == "circle" else len(qs)
    for k in range(steps):
        if mode == "circle":
            w, t = math.pi, k / 500.0
            p_d = p0 + 0.15 * np.array([0.0, math.cos(w * t) - 1.0, math.sin(w * t)])
            v_d = 0.15 * w * np.array([0.0, -math.sin(w * t), math.cos(w * t)])
            if k < len(qs):
                q = qs[k]
        else:
            q = qs[k]
            p_d, v_d = p0, np.zeros(3)
        state.update(q)
        step = ctrl.step(state, ReferenceSample(p_d, v_d, quat, np.zeros(3)), obstacles)
        rows.append(_record_step(step))
        used.append(np.array(q))
        if mode == "circle":
            q = q + step.u / 500.0
    out = {f: np.array([r[f] for r in rows]) for f in _FIELDS}
    return out, np.array(used)


def _record() -> None:  # pragma: no cover - run by hand with the old code
    import warnings

    arrays = {}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for name, (robot, kw, obstacles, mode) in _scenes().items():
            out, qs = _run(name, robot, kw, obstacles, mode)
            arrays[f"{name}/q"] = qs
            for f, v in out.items():
                arrays[f"{name}/{f}"] = v
    DATA.parent.mkdir(exist_ok=True)
    np.savez_compressed(DATA, **arrays)


_TOL = {"peers": 1e-9, "shapes": 1e-9, "shapes_eta03": 1e-9, "mixed": 1e-9, "octree": 1e-9}


@pytest.mark.parametrize("name", list(_scenes()))
def test_avoidance_cycle_equals_frozen_outputs(name):
    _check(name)


@pytest.mark.parametrize("name", ["peers", "octree", "mixed"])
def test_avoidance_cycle_equals_frozen_outputs_fast_off(name):
    """With the switch off every pair goes through Coal as at e7fdd3c: 1e-12 for every
    distance term and σ; u to 1e-9, because with the switch off the kinematic step is its
    numpy definition (``step_reference``, branch names), which the recording computed with the
    compiled kernel (equal to rounding, amplified by the damped pseudo-inverse)."""
    with hrica.fast.disabled():
        _check(name, 1e-12, u_tol=1e-9)


def _check(name, tol=None, u_tol=None):
    frozen = np.load(DATA)
    robot, kw, obstacles, mode = _scenes()[name]
    out, _ = _run(name, robot, kw, obstacles, mode, qs=frozen[f"{name}/q"])
    tol = _TOL.get(name, 1e-12) if tol is None else tol
    for f in _FIELDS:
        ref = frozen[f"{name}/{f}"]
        assert out[f].shape == ref.shape, f
        if ref.dtype == bool:
            np.testing.assert_array_equal(out[f], ref, err_msg=f"{name}: {f}")
        elif f == "u" and u_tol is not None:
            np.testing.assert_allclose(out[f], ref, rtol=0, atol=u_tol, err_msg=f"{name}: u")
        else:
            # σ carries 1/η³ (up to 1e6 near η_min): a relative tolerance as well where η is
            # measured anew (Coal's GJK answers in the file are accurate to ≈ 1e-11 m)
            rtol = 0.0 if tol < 1e-10 else (1e-8 if f == "sigma" else tol)
            np.testing.assert_allclose(out[f], ref, rtol=rtol, atol=tol, err_msg=f"{name}: {f}")


if __name__ == "__main__":  # pragma: no cover
    _record()
    sys.exit(0)
