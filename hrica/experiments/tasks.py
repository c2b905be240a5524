"""The tasks of the paper's two experiments (§VI)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pinocchio as pin

from ..references import ConstantPose, WaypointPath
from ..robots.robot import Robot

__all__ = [
    "P0",
    "R0",
    "experiment_camera",
    "experiment_human",
    "experiment_reference",
    "experiment_start",
]

#: Where the experiments' Kinect looks: the left arm's working area. The paper puts the sensor
#: 2.25 m in front of the robot at 0.96 m height, facing it; aimed at the robot's centre
#: line, its 57° field of view would cut off the operator standing at the left arm.
CAMERA_TARGET = (0.5, 0.6, 1.1)

#: The paper's initial end-effector position p0 [m] (Experiment 1), base frame.
P0 = np.array([0.816, 0.656, 1.337])
#: The paper's R0 = I (in hrica's ``left_ee`` frame: tool pointing forward).
R0 = np.eye(3)

#: Offset of the start configuration from ``q_home`` for Experiment 1 [rad]: the arm starts
#: near p0 (about 4 cm and 6 degrees away) and regulates to it.
_EXP1_START_OFFSET = np.array([0.03, -0.04, 0.05, 0.03, -0.05, 0.04, 0.06, -0.06])


def experiment_start(number: int, robot: Robot) -> np.ndarray:
    """Start configuration θ(0) [rad], shape (n,): near p0 for 1, at p0 for 2."""
    q = np.array(robot.q_home, dtype=float)
    if number == 1 and robot.nq == len(_EXP1_START_OFFSET):
        q = q + _EXP1_START_OFFSET
    return q


def experiment_reference(
    number: int,
    robot: Robot,
    *,
    width: float = 0.3,
    height: float = 0.2,
    segment_time: float = 3.0,
) -> ConstantPose | WaypointPath:
    """The reference of Experiment ``number``.

    1. Regulation at p0, R0 (for robots other than the DIA10: the home pose).
    2. A ``width`` × ``height`` [m] rectangle in the vertical y–z plane through p0 (the plane
       faces the operator standing in front of the robot), four waypoints visited in a loop
       with ``segment_time`` [s] per side at constant orientation R0. p0 is its outer upper
       corner and the rectangle extends toward the body (−y) and down (−z): p0 is already
       0.70 m of the wrist's 0.72 m reach from the shoulder, so a rectangle centred on p0
       would leave the workspace at R0.
    """
    if robot.name.startswith("dia10"):
        p0, R = P0, R0
    else:
        data = robot.model.createData()
        pin.framesForwardKinematics(robot.model, data, robot.q_home)
        M = data.oMf[robot.frame_id(robot.ee_frame)]
        p0, R = M.translation.copy(), M.rotation.copy()
    if number == 1:
        return ConstantPose(p0, R)
    if number == 2:
        corners = p0 + np.array(
            [[0.0, 0.0, 0.0], [0.0, -width, 0.0], [0.0, -width, -height], [0.0, 0.0, -height]]
        )
        return WaypointPath(corners, segment_time, R, loop=True)
    raise ValueError(f"experiment must be 1 or 2, got {number}")


def experiment_human(number: int) -> Any:
    """The operator's scripted motion in Experiment ``number`` (see :mod:`hrica.scene.motions`).

    The operator walks up to the front-left of the robot, reaches the right hand toward the
    arm and walks away again (:class:`~hrica.scene.walk_and_reach.WalkAndReach`): once in
    Experiment 1, three times in Experiment 2. Without avoidance the hand ends 4 cm inside
    the (still) upper arm; the wrist stays 0.145 m away: the paper's end-effector repulsion
    can move the tool by only v_max/K_p = 5 mm against the position law, so an operator who
    walks into the tool itself cannot be avoided without giving up the task.
    """
    from ..scene.walk_and_reach import WalkAndReach

    if number == 1:
        return WalkAndReach(near=(0.85, 1.05), walk_time=2.5, reach_time=4.0)
    if number == 2:
        return WalkAndReach(near=(0.85, 1.05), walk_time=1.5, reach_time=2.5, cycles=3, pause=2.0)
    raise ValueError(f"experiment must be 1 or 2, got {number}")


def experiment_camera(resolution: str = "320x240") -> Any:
    """The experiments' Kinect v1: the paper's placement, aimed at :data:`CAMERA_TARGET`."""
    from ..perception import DepthCamera
    from ..perception.camera import PAPER_CAMERA_EYE

    return DepthCamera.kinect_v1(resolution).aimed(PAPER_CAMERA_EYE, CAMERA_TARGET)
