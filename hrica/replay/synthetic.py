"""``record_sim``: a synthetic Kinect run as a :class:`~hrica.replay.Recording`.

The robot swings its joints about q_home, θ(t) = θ_home + a sin(2π f t + φ_i), while the
operator of Experiment 1 walks up and reaches toward it; the synthetic Kinect of the
experiments (paper placement, 320×240) renders the scene at ``frame_rate``; joint states come
at ``joint_rate``, their names in reverse model order plus one joint the model does not have
(``"gripper_joint"``, which a replay ignores). The camera's extrinsics are two ``/tf_static``
transforms: base → ``camera_link`` (x forward) → ``camera_depth_optical_frame`` (z forward).
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..robots.robot import Robot
from .recording import BagError, CameraInfo, DepthImage, JointStates, Recording, Transform

__all__ = [
    "CAMERA_FRAME",
    "CAMERA_LINK",
    "OPTICAL_IN_LINK",
    "base_frame_of",
    "record_sim",
    "sim_configuration",
]

CAMERA_LINK = "camera_link"
CAMERA_FRAME = "camera_depth_optical_frame"
#: The ROS optical frame in its camera link: z forward, x right, y down (REP 103).
OPTICAL_IN_LINK = pin.SE3(
    np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), np.zeros(3)
)
#: Start of the synthetic recordings [ns] (a 2023 UNIX time, as a real bag would have).
START_NS = 1_700_000_000 * 1_000_000_000


def base_frame_of(robot: Robot) -> str:
    """The robot's base frame name in ``/tf``: the URDF's root link."""
    return str(robot.model.frames[1].name) if len(robot.model.frames) > 1 else "world"


def sim_configuration(
    robot: Robot, t: float | NDArray[np.float64], amplitude: float = 0.15, freq: float = 0.4
) -> NDArray[np.float64]:
    """θ(t) of the synthetic run, shape (n,) or (len(t), n) [rad], inside the limits."""
    n = robot.nq
    phase = np.linspace(0.0, np.pi, n)
    tt = np.asarray(t, dtype=float)[..., None]
    q = robot.q_home + amplitude * np.sin(2 * np.pi * freq * tt + phase)
    return np.clip(q, robot.lower, robot.upper)


def record_sim(
    robot: Robot,
    *,
    duration: float = 2.0,
    frame_rate: float = 15.0,
    joint_rate: float = 100.0,
    encoding: Literal["16UC1", "32FC1"] = "16UC1",
    human: bool = True,
    human_start: float = 4.0,
    seed: int = 0,
    noise: bool = True,
    resolution: str = "320x240",
) -> tuple[Recording, pin.SE3]:
    """Render a synthetic run; return the recording and the camera pose T_base_camera.

    Args:
        robot: The robot (rendered as its collision capsules).
        duration: Length [s].
        frame_rate: Depth frames per second [Hz].
        joint_rate: Joint states per second [Hz].
        encoding: ``"16UC1"`` (uint16 mm, 0 = no measurement) or ``"32FC1"`` (float32 m,
            NaN = no measurement).
        human: The operator of Experiment 1 in the scene.
        human_start: Time of the operator's walk at which the recording starts [s] (at 4 s
            the operator is reaching toward the arm).
        seed: Seed of the Kinect noise.
        noise: Kinect v1 depth noise.
        resolution: ``"320x240"`` or ``"640x480"``.
    """
    from ..scenarios.paper import experiment_camera, experiment_human
    from ..scene import KinectNoise, Scene, SyntheticKinect
    from ..scene.scene import paper_environment

    if encoding not in ("16UC1", "32FC1"):
        raise BagError(f"encoding must be 16UC1 or 32FC1, got {encoding!r}")
    camera = experiment_camera(resolution)
    motion = experiment_human(1)
    scene = Scene(robot, paper_environment(), [_Shifted(motion, human_start)] if human else [])
    kinect = SyntheticKinect(camera, KinectNoise() if noise else KinectNoise.off(), seed=seed)
    frames = []
    n_frames = int(np.floor(duration * frame_rate)) + 1
    for k in range(n_frames):
        ns = START_NS + round(k * 1e9 / frame_rate)
        t = (ns - START_NS) * 1e-9
        z = kinect.render(scene, t, sim_configuration(robot, t)).depth
        if encoding == "16UC1":
            depth = np.rint(z * 1000.0).astype(np.uint16)
        else:
            depth = np.where(z > 0, z, np.nan).astype(np.float32)
        frames.append(DepthImage(ns, depth, encoding, CAMERA_FRAME))
    n_joints = int(np.floor(duration * joint_rate)) + 1
    stamps = START_NS + np.round(np.arange(n_joints) * 1e9 / joint_rate).astype(np.int64)
    q = sim_configuration(robot, (stamps - START_NS) * 1e-9)
    names = (*reversed(robot.joint_names), "gripper_joint")
    positions = np.column_stack([q[:, ::-1], np.full(n_joints, 0.01)])
    info = CameraInfo(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy,
                      "plumb_bob", (0.0,) * 5, CAMERA_FRAME)  # fmt: skip
    link_pose = camera.pose * OPTICAL_IN_LINK.inverse()
    base = base_frame_of(robot)
    tf = [
        Transform(START_NS, base, CAMERA_LINK, link_pose, True),
        Transform(START_NS, CAMERA_LINK, CAMERA_FRAME, OPTICAL_IN_LINK, True),
    ]
    rec = Recording(frames, info, JointStates(stamps, names, positions), tf, "record_sim")
    return rec, camera.pose


class _Shifted:
    """A human motion started ``offset`` seconds into it."""

    def __init__(self, motion, offset: float) -> None:
        self.motion = motion
        self.offset = float(offset)
        self.model = motion.model

    def pose(self, t: float):
        return self.motion.pose(t + self.offset)

    def capsules(self, t: float):
        return self.motion.capsules(t + self.offset)

    @property
    def duration(self) -> float:
        return float(self.motion.duration) - self.offset
