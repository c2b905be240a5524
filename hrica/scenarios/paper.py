r"""The paper's Experiments 1 and 2 (§VI) as :class:`Scenario` values, for any robot.

The DIA10's scenarios are the paper's: p0 = [0.816, 0.656, 1.337] m, R0 = I, the operator of
:class:`~hrica.scene.WalkAndReach` standing at (0.85, 1.05) m, the Kinect 2.25 m in front
aimed at the left arm's working area. For another robot the same script is placed relative
to *its* workspace (:func:`workspace_placement`): the task point p0 is the tool position at
``q_home`` and the operator stands where the DIA10's operator stands relative to the DIA10's
tool (0.39 m beside it), rotated about the base z axis by the difference of the tools'
bearings β = atan2(y, x); the shoulder flexion at full reach is lowered so the hand points
at the tool's height, arccos((1.35 m − z0) / 0.75 m) clipped to [0.4, 1.45] rad; the Kinect
stays at the paper's eye point, aimed at the middle between the tool and the operator.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..exceptions import InvalidParameterError
from ..robots.robot import Robot
from .scenario import Scenario

__all__ = [
    "CAMERA_TARGET",
    "P0",
    "R0",
    "Placement",
    "experiment",
    "experiment_camera",
    "experiment_human",
    "experiment_reference",
    "experiment_start",
    "workspace_placement",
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
#: The DIA10 operator's floor points (far, near) [m] and full-reach shoulder flexion [rad].
_FAR, _NEAR, _ELEVATION = (2.0, 1.7), (0.85, 1.05), 1.45
#: Shoulder height [m] and arm length [m] of the human model (for the reach elevation).
_SHOULDER_Z, _ARM_LENGTH = 1.35, 0.75


class Placement(NamedTuple):
    """Where the scripted operator walks and what the camera looks at, for one robot.

    Attributes:
        p0: Task point [m], shape (3,). R: Task orientation, shape (3, 3).
        far, near: Floor points (x, y) [m] of the walk. elevation: Shoulder flexion [rad].
        camera_target: Point the Kinect is aimed at [m], shape (3,).
    """

    p0: NDArray[np.float64]
    R: NDArray[np.float64]
    far: tuple[float, float]
    near: tuple[float, float]
    elevation: float
    camera_target: tuple[float, float, float]


_DIA10 = Placement(P0, R0, _FAR, _NEAR, _ELEVATION, CAMERA_TARGET)


def _is_dia10(robot: Robot | None) -> bool:
    return robot is None or robot.name.startswith("dia10")


def tool_pose(robot: Robot) -> pin.SE3:
    """The end-effector pose at ``q_home`` (base frame)."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, robot.q_home)
    return data.oMf[robot.frame_id(robot.ee_frame)]


def reach_elevation(z: float) -> float:
    """Shoulder flexion [rad] of a full reach that points the hand at height ``z`` [m]:
    arccos((1.35 m − z) / 0.75 m), clipped to [0.4, 1.45] rad."""
    ratio = np.clip((_SHOULDER_Z - z) / _ARM_LENGTH, -1.0, 1.0)
    return float(np.clip(np.arccos(ratio), 0.4, _ELEVATION))


def workspace_placement(robot: Robot | None) -> Placement:
    """The experiments' placement for ``robot`` (the DIA10's literal numbers for the DIA10
    and for ``None``)."""
    if _is_dia10(robot):
        return _DIA10
    M = tool_pose(robot)
    p0, R = M.translation.copy(), M.rotation.copy()
    beta = float(np.arctan2(p0[1], p0[0])) - float(np.arctan2(P0[1], P0[0]))
    c, s = np.cos(beta), np.sin(beta)
    rot = np.array([[c, -s], [s, c]])

    def moved(point: tuple[float, float]) -> tuple[float, float]:
        x, y = p0[:2] + rot @ (np.asarray(point) - P0[:2])
        return float(x), float(y)

    near, far = moved(_NEAR), moved(_FAR)
    elevation = reach_elevation(p0[2])
    mid = (p0[:2] + np.asarray(near)) / 2
    target = (float(mid[0]), float(mid[1]), float(max(p0[2], 0.6)))
    return Placement(p0, R, far, near, elevation, target)


def experiment_start(number: int, robot: Robot) -> NDArray[np.float64]:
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
) -> Any:
    """The reference of Experiment ``number``.

    1. Regulation at p0, R0 (for robots other than the DIA10: the home pose).
    2. A ``width`` × ``height`` [m] rectangle in the vertical y–z plane through p0 (the plane
       faces the operator standing in front of the robot), four waypoints visited in a loop
       with ``segment_time`` [s] per side at constant orientation R0. p0 is its outer upper
       corner and the rectangle extends toward the body (−y) and down (−z): p0 is already
       0.70 m of the wrist's 0.72 m reach from the shoulder, so a rectangle centred on p0
       would leave the workspace at R0.
    """
    from ..references import ConstantPose, WaypointPath

    _check(number)
    where = workspace_placement(robot)
    p0, R = where.p0, where.R
    if number == 1:
        return ConstantPose(p0, R)
    corners = p0 + np.array(
        [[0.0, 0.0, 0.0], [0.0, -width, 0.0], [0.0, -width, -height], [0.0, 0.0, -height]]
    )
    return WaypointPath(corners, segment_time, R, loop=True)


def experiment_human(number: int, robot: Robot | None = None) -> Any:
    """The operator's scripted motion in Experiment ``number`` (see :mod:`hrica.scene.motions`).

    The operator walks up to the front-left of the robot, reaches the right hand toward the
    arm and walks away again (:class:`~hrica.scene.walk_and_reach.WalkAndReach`): once in
    Experiment 1, three times in Experiment 2. Without avoidance the hand ends 4 cm inside
    the (still) upper arm; the wrist stays 0.145 m away: the paper's end-effector repulsion
    can move the tool by only v_max/K_p = 5 mm against the position law, so an operator who
    walks into the tool itself cannot be avoided without giving up the task. ``robot``
    (default the DIA10) places the walk in that robot's workspace.
    """
    from ..scene.walk_and_reach import WalkAndReach

    _check(number)
    w = workspace_placement(robot)
    kw = dict(far=w.far, near=w.near, elevation=w.elevation)
    if number == 1:
        return WalkAndReach(walk_time=2.5, reach_time=4.0, **kw)
    return WalkAndReach(walk_time=1.5, reach_time=2.5, cycles=3, pause=2.0, **kw)


def experiment_camera(resolution: str = "320x240", robot: Robot | None = None) -> Any:
    """The experiments' Kinect v1: the paper's placement, aimed at the robot's working area
    (:data:`CAMERA_TARGET` for the DIA10)."""
    from ..perception import DepthCamera
    from ..perception.camera import PAPER_CAMERA_EYE

    target = workspace_placement(robot).camera_target
    return DepthCamera.kinect_v1(resolution).aimed(PAPER_CAMERA_EYE, target)


def experiment(
    number: int,
    robot: Robot,
    *,
    duration_s: float | None = None,
    human: bool = True,
    resolution: str = "320x240",
    **timing: Any,
) -> Scenario:
    """Experiment ``number`` (1: regulation at p0; 2: the rectangle) on ``robot``.

    Args:
        duration_s: Simulated time [s] (default 20 s for 1, 24 s for 2: two loops).
        human: Include the operator (and the camera).
        resolution: The Kinect's, ``"320x240"`` or ``"640x480"``.
        timing: ``seed``, ``control_rate_hz``, ``sensor_rate_hz``, ``perception_latency_s``
            (:class:`~hrica.scenarios.Timing`).
    """
    _check(number)
    duration = (20.0 if number == 1 else 24.0) if duration_s is None else float(duration_s)
    return Scenario(
        robot,
        experiment_reference(number, robot),
        start=experiment_start(number, robot),
        people=(experiment_human(number, robot),) if human else (),
        cameras=(experiment_camera(resolution, robot),),
        duration_s=duration,
        name=f"experiment {number}",
        **timing,
    )


def _check(number: int) -> None:
    if number not in (1, 2):
        raise InvalidParameterError(f"experiment number must be 1 or 2, got {number!r}")
