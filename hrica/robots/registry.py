"""``load_robot`` and ``available_robots``: the robots hrica knows by name."""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..exceptions import ConfigurationError, ModelLoadError, UnknownRobotError
from .capsules import capsulize
from .dia10 import DIA10_ARM_JOINTS, DIA10_P0_CONFIGURATION, dia10_srdf, dia10_urdf
from .example_robot_data import example_robot_data_share
from .robot import Robot
from .urdf import load_robot_file, load_urdf

__all__ = [
    "DEFAULT_RIGHT_ARM_POSTURE",
    "RobotSpec",
    "available_robots",
    "is_robot_path",
    "load_robot",
]

#: Posture [rad] at which ``dia10_left`` locks the right arm (right_s ... right_t): folded down
#: and forward, flange at (0.30, -0.42, 0.80) m pointing down, clear of torso and column.
DEFAULT_RIGHT_ARM_POSTURE = (1.045, 0.056, -0.164, -2.119, -2.179, -0.887, -0.72)


@dataclass(frozen=True)
class _ErdSpec:
    urdf: str
    srdf: str | None
    ee_frame: str
    locked: Mapping[str, float]
    home: tuple[float, ...]


_UR_HOME = (0.0, -1.2, 1.6, -1.9, -1.5708, 0.0)
_ERD: dict[str, _ErdSpec] = {
    "panda": _ErdSpec(  # Franka Emika Panda, 7 DOF (fingers locked), capsule collision model
        "panda_description/urdf/panda_collision.urdf",
        "panda_description/srdf/panda.srdf",
        "panda_hand_tcp",
        {"panda_finger_joint1": 0.02, "panda_finger_joint2": 0.02},
        (0.0, -0.785398, 0.0, -2.35619, 0.0, 1.5707, 0.785398),
    ),
    # Universal Robots UR3, UR5, UR10: 6 DOF
    "ur3": _ErdSpec("ur_description/urdf/ur3_robot.urdf", None, "tool0", {}, _UR_HOME),
    "ur5": _ErdSpec(
        "ur_description/urdf/ur5_robot.urdf", "ur_description/srdf/ur5.srdf", "tool0", {}, _UR_HOME
    ),
    "ur10": _ErdSpec("ur_description/urdf/ur10_robot.urdf", None, "tool0", {}, _UR_HOME),
}


@dataclass(frozen=True)
class RobotSpec:
    """A robot name or path with the options of :func:`load_robot`, as a (picklable) value.

    ``load_robot(spec)`` loads it; ``str(spec)`` is ``name``; :meth:`options` the options that
    are set (the ``robot_options`` of a result JSON). ``hrica experiment`` / ``demo`` build
    one from ``--robot PATH.urdf --srdf ... --lock JOINT=VALUE``.
    """

    name: str
    ee_frame: str | None = None
    srdf: str | None = None
    package_dirs: tuple[str, ...] = ()
    locked_joints: tuple[tuple[str, float], ...] = ()
    home: tuple[float, ...] | None = None

    def __str__(self) -> str:
        return self.name

    def options(self) -> dict[str, object]:
        """The options that are set, JSON-ready (empty: the name alone)."""
        out: dict[str, object] = {}
        for key, value in (("ee_frame", self.ee_frame), ("srdf", self.srdf),
                           ("package_dirs", list(self.package_dirs)),
                           ("locked_joints", dict(self.locked_joints)),
                           ("home", None if self.home is None else list(self.home))):  # fmt: skip
            if value:
                out[key] = value
        return out

    def load(self) -> Robot:
        """:func:`load_robot` with these options."""
        return load_robot(
            self.name, self.ee_frame, srdf=self.srdf, package_dirs=self.package_dirs,
            locked_joints=dict(self.locked_joints) or None, home=self.home,
        )  # fmt: skip


def available_robots() -> list[str]:
    """Names accepted by :func:`load_robot`."""
    return ["dia10", "dia10_left", *sorted(_ERD)]


def load_robot(
    name: str | os.PathLike[str] | RobotSpec,
    ee_frame: str | None = None,
    *,
    right_arm_posture: tuple[float, ...] | np.ndarray | None = None,
    srdf: str | os.PathLike[str] | None = None,
    package_dirs: Sequence[str | os.PathLike[str]] = (),
    locked_joints: Mapping[str, float] | None = None,
    home: Sequence[float] | np.ndarray | None = None,
) -> Robot:
    """Load a robot by name, or any fixed-base arm from its URDF file.

    Args:
        name: One of :func:`available_robots`: ``"dia10"`` (15 axes), ``"dia10_left"`` (the
            paper's n = 8: waist + left arm, right arm locked), or an example-robot-data arm;
            or the path of a ``.urdf`` file (see :func:`~hrica.robots.urdf.load_urdf`) or of
            a ``.json`` robot description (:func:`~hrica.robots.urdf.load_robot_file`); or
            a :class:`RobotSpec` (a name or path with these options).
        ee_frame: End-effector frame; defaults to ``left_ee`` for the DIA10, the tool frame
            for the others, the one leaf frame at the chain's tip for a URDF file.
        right_arm_posture: For ``dia10_left``: the 7 locked right-arm angles [rad]
            (default :data:`DEFAULT_RIGHT_ARM_POSTURE`).
        srdf, package_dirs, locked_joints, home: For a URDF file: the SRDF that disables
            self-collision pairs, the folders of ``package://`` meshes, joints fixed at a
            value, q_home [rad].

    Raises:
        UnknownRobotError: ``name`` is not known (the message lists the valid names).
        InvalidFrameError: ``ee_frame`` is not a frame of the model.
        ModelLoadError: The URDF/SRDF cannot be read or describes no arm hrica can drive.
    """
    if isinstance(name, RobotSpec):
        if (
            ee_frame
            or srdf
            or package_dirs
            or locked_joints
            or home is not None
            or (right_arm_posture is not None)
        ):
            raise ConfigurationError(f"{name}: a RobotSpec carries its own options")
        return name.load()
    if is_robot_path(name):
        if right_arm_posture is not None:
            raise ConfigurationError("right_arm_posture applies to 'dia10_left' only")
        if os.fspath(name).lower().endswith(".json"):
            if ee_frame or srdf or package_dirs or locked_joints or home is not None:
                raise ConfigurationError(f"{name}: the description file sets the options")
            return load_robot_file(name)
        return load_urdf(
            name, srdf=srdf, ee_frame=ee_frame, package_dirs=package_dirs,
            locked_joints=locked_joints, home=home,
        )  # fmt: skip
    name = str(name)
    if name not in available_robots():
        err = UnknownRobotError(name, available_robots())
        err.args = (f"{err}; or the path of an existing .urdf file or .json robot description",)
        raise err
    if srdf is not None or package_dirs or locked_joints or home is not None:
        raise ConfigurationError(
            "srdf, package_dirs, locked_joints and home apply to a URDF path, not to the "
            f"registered robot {name!r}"
        )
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


def _load_erd(name: str, ee_frame: str | None) -> Robot:
    spec = _ERD[name]
    share = example_robot_data_share()
    root = share / "example-robot-data" / "robots"
    urdf = root / spec.urdf
    if not urdf.is_file():
        raise ModelLoadError(f"{name}: URDF {urdf} is missing from example-robot-data")
    return load_urdf(
        urdf,
        srdf=root / spec.srdf if spec.srdf else None,
        ee_frame=ee_frame or spec.ee_frame,
        package_dirs=[share],
        locked_joints=spec.locked,
        home=spec.home,
        name=name,
    )


def is_robot_path(name: str | os.PathLike[str]) -> bool:
    """True if ``name`` is an existing file (a ``.urdf``, or a ``.json`` robot description)
    and not a registered robot name (a name always means the registered robot)."""
    s = os.fspath(name)
    return s not in available_robots() and os.path.isfile(s)
