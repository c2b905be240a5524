"""``load_robot`` and ``available_robots``: the robots hrica knows by name."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from ..exceptions import ConfigurationError, ModelLoadError, UnknownRobotError
from .capsules import capsulize
from .dia10 import DIA10_ARM_JOINTS, DIA10_P0_CONFIGURATION, dia10_srdf, dia10_urdf
from .example_robot_data import example_robot_data_share
from .robot import Robot

__all__ = ["DEFAULT_RIGHT_ARM_POSTURE", "available_robots", "load_robot"]

#: Posture [rad] at which ``dia10_left`` locks the right arm (right_s ... right_t): folded down
#: and forward, flange at (0.30, -0.42, 0.80) m pointing down, clear of torso and column.
DEFAULT_RIGHT_ARM_POSTURE = (1.045, 0.056, -0.164, -2.119, -2.179, -0.887, -0.72)


@dataclass(frozen=True)
class _ErdSpec:
    urdf: str
    srdf: str | None
    ee_frame: str
    locked: Mapping[str, float]
    description: str


_ERD: dict[str, _ErdSpec] = {
    "panda": _ErdSpec(
        "panda_description/urdf/panda_collision.urdf",
        "panda_description/srdf/panda.srdf",
        "panda_hand_tcp",
        {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02},
        "Franka Emika Panda, 7 DOF (fingers locked), capsule collision model",
    ),
    "ur3": _ErdSpec(
        "ur_description/urdf/ur3_robot.urdf", None, "tool0", {}, "Universal Robots UR3, 6 DOF"
    ),
    "ur5": _ErdSpec(
        "ur_description/urdf/ur5_robot.urdf",
        "ur_description/srdf/ur5.srdf",
        "tool0",
        {},
        "Universal Robots UR5, 6 DOF",
    ),
    "ur10": _ErdSpec(
        "ur_description/urdf/ur10_robot.urdf", None, "tool0", {}, "Universal Robots UR10, 6 DOF"
    ),
}

_HOME: dict[str, tuple[float, ...]] = {
    "panda": (0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398),
    "ur3": (0.0, -1.2, 1.6, -1.9, -1.5708, 0.0),
    "ur5": (0.0, -1.2, 1.6, -1.9, -1.5708, 0.0),
    "ur10": (0.0, -1.2, 1.6, -1.9, -1.5708, 0.0),
}


def available_robots() -> list[str]:
    """Names accepted by :func:`load_robot`."""
    return ["dia10", "dia10_left", *sorted(_ERD)]


def load_robot(
    name: str,
    ee_frame: str | None = None,
    *,
    right_arm_posture: tuple[float, ...] | np.ndarray | None = None,
) -> Robot:
    """Load a robot by name.

    Args:
        name: One of :func:`available_robots`: ``"dia10"`` (15 axes), ``"dia10_left"`` (the
            paper's n = 8: waist + left arm, right arm locked), or an example-robot-data arm.
        ee_frame: End-effector frame; defaults to ``left_ee`` for the DIA10, the tool frame
            for the others.
        right_arm_posture: For ``dia10_left``: the 7 locked right-arm angles [rad]
            (default :data:`DEFAULT_RIGHT_ARM_POSTURE`).

    Raises:
        UnknownRobotError: ``name`` is not known (the message lists the valid names).
        InvalidFrameError: ``ee_frame`` is not a frame of the model.
        ModelLoadError: The URDF/SRDF cannot be read.
    """
    loaders: dict[str, Callable[[], Robot]] = {
        "dia10": lambda: _load_dia10(ee_frame),
        "dia10_left": lambda: _load_dia10_left(ee_frame, right_arm_posture),
        **{k: (lambda k=k: _load_erd(k, ee_frame)) for k in _ERD},  # type: ignore[misc]
    }
    if name not in loaders:
        raise UnknownRobotError(name, available_robots())
    if right_arm_posture is not None and name != "dia10_left":
        raise ConfigurationError("right_arm_posture applies to 'dia10_left' only")
    return loaders[name]()


def _pairs(
    geom: pin.GeometryModel, model: pin.Model, srdf: str | None, srdf_is_xml: bool
) -> tuple[tuple[int, int], ...]:
    geom.addAllCollisionPairs()
    if srdf is not None:
        try:
            if srdf_is_xml:
                pin.removeCollisionPairsFromXML(model, geom, srdf, False)
            else:
                pin.removeCollisionPairs(model, geom, srdf, False)
        except Exception as exc:  # pinocchio raises plain RuntimeError/ValueError
            raise ModelLoadError(f"cannot apply SRDF {srdf[:80]!r}: {exc}") from exc
    return tuple((int(p.first), int(p.second)) for p in geom.collisionPairs)


def _build_dia10() -> tuple[pin.Model, pin.GeometryModel, pin.GeometryModel]:
    urdf = dia10_urdf()
    model = pin.buildModelFromXML(urdf)
    collision = pin.buildGeomFromUrdfString(model, urdf, pin.COLLISION)
    visual = pin.buildGeomFromUrdfString(model, urdf, pin.VISUAL)
    return model, capsulize(collision), capsulize(visual)


def _load_dia10(ee_frame: str | None) -> Robot:
    model, collision, visual = _build_dia10()
    pairs = _pairs(collision, model, dia10_srdf(), True)
    q = np.zeros(model.nq)
    q[:8] = DIA10_P0_CONFIGURATION
    q[8:] = DEFAULT_RIGHT_ARM_POSTURE
    return Robot("dia10", model, collision, visual, ee_frame or "left_ee", q, pairs)


def _load_dia10_left(ee_frame: str | None, posture: tuple[float, ...] | np.ndarray | None) -> Robot:
    model, collision, visual = _build_dia10()
    right = np.asarray(DEFAULT_RIGHT_ARM_POSTURE if posture is None else posture, dtype=float)
    if right.shape != (7,) or not np.all(np.isfinite(right)):
        raise ConfigurationError(
            f"right_arm_posture must be 7 finite angles [rad] (right_s ... right_t), got {right!r}"
        )
    q_ref = np.zeros(model.nq)
    q_ref[8:] = right
    lo, hi = model.lowerPositionLimit[8:], model.upperPositionLimit[8:]
    if np.any(right < lo) or np.any(right > hi):
        raise ConfigurationError(f"right_arm_posture {right.tolist()} is outside the joint limits")
    lock = [model.getJointId(f"right_{j}") for j in DIA10_ARM_JOINTS]
    reduced, (rcol, rvis) = pin.buildReducedModel(model, [collision, visual], lock, q_ref)
    pairs = _pairs(rcol, reduced, dia10_srdf(), True)
    return Robot(
        "dia10_left", reduced, rcol, rvis, ee_frame or "left_ee",
        np.array(DIA10_P0_CONFIGURATION, dtype=float), pairs,
    )  # fmt: skip


def _mesh_to_capsule(geom: pin.GeometryModel) -> pin.GeometryModel:
    """Replace each mesh by the capsule that encloses its vertices (axis by PCA)."""
    out = pin.GeometryModel()
    for go in geom.geometryObjects:
        g = go.geometry
        if isinstance(g, coal.BVHModelBase):
            v = np.asarray(g.vertices(), dtype=float)
            if len(v) < 2:
                continue
            c = v.mean(axis=0)
            _, _, vt = np.linalg.svd(v - c, full_matrices=False)
            axis = vt[0]
            t = (v - c) @ axis
            radial = np.linalg.norm((v - c) - np.outer(t, axis), axis=1)
            r = float(radial.max())
            # shrink the segment so that its end spheres still cover the extreme vertices
            cap = np.sqrt(np.maximum(r**2 - radial**2, 0.0))  # half-chord of each vertex
            t_hi = float(np.max(t - cap))
            t_lo = float(np.min(t + cap))
            if t_hi < t_lo:
                t_hi = t_lo = 0.5 * (t_hi + t_lo)
            mid = c + 0.5 * (t_hi + t_lo) * axis
            length = max(t_hi - t_lo, 1e-6)
            z = np.array([0.0, 0.0, 1.0])
            rot = pin.Quaternion.FromTwoVectors(z, axis).matrix()
            local = pin.SE3(rot, mid)
            new = pin.GeometryObject(
                go.name, go.parentJoint, go.parentFrame, go.placement * local,
                coal.Capsule(r, length),
            )  # fmt: skip
            out.addGeometryObject(new)
        else:
            out.addGeometryObject(go.copy())
    return out


def _load_erd(name: str, ee_frame: str | None) -> Robot:
    spec = _ERD[name]
    share = example_robot_data_share()
    root = share / "example-robot-data" / "robots"
    urdf = root / spec.urdf
    if not urdf.is_file():
        raise ModelLoadError(f"{name}: URDF {urdf} is missing from example-robot-data")
    try:
        model, collision, visual = pin.buildModelsFromUrdf(str(urdf), package_dirs=[str(share)])
    except (RuntimeError, ValueError) as exc:
        raise ModelLoadError(f"{name}: cannot parse {urdf}: {exc}") from exc
    collision = _mesh_to_capsule(capsulize(collision))
    if spec.locked:
        q_ref = pin.neutral(model)
        for j, v in spec.locked.items():
            q_ref[model.idx_qs[model.getJointId(j)]] = v
        lock = [model.getJointId(j) for j in spec.locked]
        model, (collision, visual) = pin.buildReducedModel(model, [collision, visual], lock, q_ref)
    srdf = str(root / spec.srdf) if spec.srdf else None
    pairs = _pairs(collision, model, srdf, False)
    return Robot(
        name, model, collision, visual, ee_frame or spec.ee_frame,
        np.array(_HOME[name], dtype=float), pairs, str(urdf),
    )  # fmt: skip
