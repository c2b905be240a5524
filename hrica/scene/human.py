r"""An articulated human: example-robot-data's ``human_description`` with a capsule per segment.

``human_description/robots/human.urdf`` is a 36-joint model (3-DOF hips, shoulders, thorax
and neck; 1–2-DOF knees, elbows, wrists, ankles) without collision bodies. Its frames are
*y up*, x forward and z to the person's right, with the root at the pelvis. We give each
body segment a capsule expressed in its joint's frame (:data:`HUMAN_SEGMENTS`, sizes below)
and place the person in the world with a *standing frame*: origin on the floor between the
feet, x the facing direction, z up. The pelvis sits :data:`PELVIS_HEIGHT` above it.

Capsule sizes [m] (segment in the URDF joint frame, radius), chosen from the model's own
joint offsets (thigh 0.439, shank 0.44, upper arm 0.276, forearm 0.287) and adult
anthropometry (shoulder width ≈ 0.44, chest depth ≈ 0.25, head ≈ 0.19 wide):

=========== ======================== ============================== =======
segment     joint                    segment a → b                  radius
=========== ======================== ============================== =======
pelvis      (root)                   (0, −.06, −.09) → (0, −.06, .09) 0.12
abdomen     middle_lumbar_X          (0, .03, 0) → (0, .20, 0)      0.13
thorax      middle_thoracic_Y        (0, .10, −.08) → (0, .10, .08)  0.14
head        middle_cervical_Y        (.01, .10, 0) → (.01, .15, 0)  0.095
upper arm   \*_shoulder_Y            (0, 0, 0) → (0, −.276, 0)      0.055
forearm     \*_elbow_Y               (0, 0, 0) → (0, −.26, 0)       0.045
hand        \*_wrist_X               (0, −.02, 0) → (0, −.14, 0)    0.045
thigh       \*_hip_Y                 (0, 0, 0) → (0, −.439, 0)      0.085
shank       \*_knee_Z                (0, 0, 0) → (0, −.44, 0)       0.06
foot        \*_ankle_X               (−.03, −.045, 0) → (.15, −.045, 0) 0.035
=========== ======================== ============================== =======

Standing upright (q = 0) the person is ≈ 1.78 m tall. Joint sign conventions of the URDF,
used by the motions: ``*_hip_Z`` > 0 swings the leg forward, ``*_knee_Z`` > 0 bends the knee,
``*_shoulder_Z`` > 0 raises the arm forward, ``*_elbow_Z`` > 0 bends the elbow.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from .._validation import as_vector
from ..exceptions import ConfigurationError, InvalidParameterError, ModelLoadError
from ..robots.capsules import Capsule
from ..robots.example_robot_data import example_robot_data_share

__all__ = [
    "HUMAN_SEGMENTS",
    "PELVIS_HEIGHT",
    "HumanModel",
    "HumanPose",
    "HumanSegment",
    "human_model",
    "standing_placement",
]

#: Height of the URDF root (pelvis) above the floor when standing with q = 0 [m]: ankle
#: 0.979 below the pelvis, plus the foot capsule (0.045 + 0.035).
PELVIS_HEIGHT = 1.059

#: URDF frame (x forward, y up, z right) → standing frame (x forward, y left, z up): Rx(+90°).
_URDF_TO_STANDING = pin.SE3(pin.utils.rotate("x", np.pi / 2), np.array([0.0, 0.0, PELVIS_HEIGHT]))


@dataclass(frozen=True)
class HumanSegment:
    """One body capsule in the frame of the joint that moves it.

    Attributes:
        name: Segment name (``"left_forearm"``).
        joint: URDF joint name, or ``"universe"`` for the pelvis (the root).
        a: Segment start in the joint frame, shape (3,) [m].
        b: Segment end in the joint frame, shape (3,) [m].
        radius: Capsule radius [m].
    """

    name: str
    joint: str
    a: tuple[float, float, float]
    b: tuple[float, float, float]
    radius: float


def _limbs(side: str) -> list[HumanSegment]:
    return [
        HumanSegment(f"{side}_upper_arm", f"{side}_shoulder_Y", (0, 0, 0), (0, -0.276, 0), 0.055),
        HumanSegment(f"{side}_forearm", f"{side}_elbow_Y", (0, 0, 0), (0, -0.26, 0), 0.045),
        HumanSegment(f"{side}_hand", f"{side}_wrist_X", (0, -0.02, 0), (0, -0.14, 0), 0.045),
        HumanSegment(f"{side}_thigh", f"{side}_hip_Y", (0, 0, 0), (0, -0.439, 0), 0.085),
        HumanSegment(f"{side}_shank", f"{side}_knee_Z", (0, 0, 0), (0, -0.44, 0), 0.06),
        HumanSegment(
            f"{side}_foot", f"{side}_ankle_X", (-0.03, -0.045, 0), (0.15, -0.045, 0), 0.035
        ),
    ]


#: The body capsules (see the module docstring for the table).
HUMAN_SEGMENTS: tuple[HumanSegment, ...] = (
    HumanSegment("pelvis", "universe", (0, -0.06, -0.09), (0, -0.06, 0.09), 0.12),
    HumanSegment("abdomen", "middle_lumbar_X", (0, 0.03, 0), (0, 0.20, 0), 0.13),
    HumanSegment("thorax", "middle_thoracic_Y", (0, 0.10, -0.08), (0, 0.10, 0.08), 0.14),
    HumanSegment("head", "middle_cervical_Y", (0.01, 0.10, 0), (0.01, 0.15, 0), 0.095),
    *_limbs("left"),
    *_limbs("right"),
)


class HumanPose(NamedTuple):
    """Where a person is and how they hold their body.

    Attributes:
        placement: Standing frame in the base frame (origin on the floor, x facing, z up).
        q: Joint angles of ``human.urdf``, shape (36,) [rad].
    """

    placement: pin.SE3
    q: NDArray[np.float64]


def standing_placement(x: float, y: float, yaw: float) -> pin.SE3:
    """Standing frame at (x, y) on the floor facing the direction ``yaw`` [rad] about z."""
    return pin.SE3(pin.utils.rotate("z", float(yaw)), np.array([float(x), float(y), 0.0]))


class HumanModel:
    """The Pinocchio model of ``human.urdf`` with the body capsules of :data:`HUMAN_SEGMENTS`.

    Args:
        urdf: Path to a ``human.urdf``; default the one of example-robot-data.

    Raises:
        ModelLoadError: the URDF cannot be found or parsed, or lacks a segment's joint.
    """

    def __init__(self, urdf: str | Path | None = None) -> None:
        if urdf is None:
            urdf = (
                example_robot_data_share()
                / "example-robot-data/robots/human_description/robots/human.urdf"
            )
        path = Path(urdf)
        if not path.is_file():
            raise ModelLoadError(f"human URDF not found at {path}")
        try:
            self.model: pin.Model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as exc:
            raise ModelLoadError(f"cannot parse {path}: {exc}") from exc
        self.urdf = path
        self.data = self.model.createData()
        names = list(self.model.names)
        self._seg_joint = []
        for s in HUMAN_SEGMENTS:
            if s.joint not in names:
                raise ModelLoadError(f"{path} has no joint {s.joint!r} for segment {s.name!r}")
            self._seg_joint.append(names.index(s.joint))
        self._a = np.array([s.a for s in HUMAN_SEGMENTS], dtype=float)
        self._b = np.array([s.b for s in HUMAN_SEGMENTS], dtype=float)
        self.radii = np.array([s.radius for s in HUMAN_SEGMENTS])
        self.segment_names = [s.name for s in HUMAN_SEGMENTS]

    @property
    def nq(self) -> int:
        """Number of joint angles (36)."""
        return int(self.model.nq)

    def joint_index(self, name: str) -> int:
        """Index in q of the joint ``name``.

        Raises:
            InvalidParameterError: unknown joint (the message lists the valid names).
        """
        names = list(self.model.names)[1:]
        if name not in names:
            raise InvalidParameterError(f"unknown human joint {name!r}; valid: {', '.join(names)}")
        return int(self.model.idx_qs[names.index(name) + 1])

    def configuration(self, **angles: float) -> NDArray[np.float64]:
        """q with the named joints set (the others 0), clipped to the URDF limits [rad]."""
        q = np.zeros(self.nq)
        for name, value in angles.items():
            q[self.joint_index(name)] = value
        return np.clip(q, self.model.lowerPositionLimit, self.model.upperPositionLimit)

    def segments(self, pose: HumanPose) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """World end points (a, b) of every body capsule, each of shape (n_seg, 3) [m]."""
        q = as_vector(pose.q, self.nq, "human q", ConfigurationError)
        pin.forwardKinematics(self.model, self.data, q)
        root = pose.placement * _URDF_TO_STANDING
        a = np.empty_like(self._a)
        b = np.empty_like(self._b)
        for k, j in enumerate(self._seg_joint):
            M = root * self.data.oMi[j]
            R, p = M.rotation, M.translation
            a[k] = R @ self._a[k] + p
            b[k] = R @ self._b[k] + p
        return a, b

    def capsules(self, pose: HumanPose) -> list[Capsule]:
        """The body capsules in the world frame (``joint`` is the URDF joint index)."""
        a, b = self.segments(pose)
        return [
            Capsule(n, j, k, a[k], b[k], float(self.radii[k]))
            for k, (n, j) in enumerate(zip(self.segment_names, self._seg_joint, strict=True))
        ]


@lru_cache(maxsize=1)
def human_model() -> HumanModel:
    """The shared default :class:`HumanModel` (loaded once)."""
    return HumanModel()
