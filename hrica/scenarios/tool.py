r"""Scenarios that come to the tool (issue #12): the most common approach in a shared cell.

Three scripted operators, on any robot (the tool point p is the end effector at ``q_home``;
on the DIA10 it is the paper's p0 = (0.816, 0.656, 1.337) m, and the task is Experiment 1's
regulation at p0), at a walking speed V [m/s] (0.5, 1.0, 1.6 in the issue):

* ``walk_across`` — along the line x = X (``crossing_distance``, default p_x + 0.234 m: 1.05 m
  on the DIA10) in front of the robot, from y = p_y − 1.856 m to y = p_y + 1.344 m (on the
  DIA10: y = −1.2 → 2.0 m, the issue's
  ``KeyframedWalk([(0, 1.05, −1.2), (6.4, 1.05, 2.0), (7.4, 1.05, 2.0)])`` at 0.5 m/s), then
  standing 1 s: the person walks through the tool's front;
* ``walk_at`` — straight at the tool along its bearing β = atan2(p_y, p_x) from 2 m beyond
  it, stopping with the body axis at X from the base (default |p_xy| + 0.3 m: the torso
  0.14 m from the tool capsule), standing 2 s, walking back;
* ``reach`` — as ``walk_at`` to X (default |p_xy| + 0.55 m), then one reach of the right arm
  toward the robot at the tool's height (3 s), and back (a tool below ≈ 0.6 m, e.g. the UR10's
  at ``q_home``, 0.37 m, is out of the standing person's reach: the hand passes above it).

The run lasts until 4 s after the walk-across ends, or 2 s after the person is back.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validation import positive
from ..exceptions import InvalidParameterError
from ..robots.robot import Robot
from .paper import experiment, reach_elevation, tool_pose
from .scenario import Scenario

__all__ = ["TOOL_APPROACHES", "tool_approach", "tool_approach_duration", "tool_point"]

TOOL_APPROACHES = ("walk_across", "walk_at", "reach")
_ACROSS_FROM, _ACROSS_TO = -1.856, 1.344  # [m] along y, relative to the tool's y
_ACROSS_AHEAD = 0.234  # [m] the walk-across line in front of the tool (DIA10: x = 1.05 m)
_APPROACH_FROM = 2.0  # [m] beyond the stop point, along the tool's bearing
_STAND_AT, _REACH_TIME = 2.0, 3.0  # [s]


def tool_point(robot: Robot) -> np.ndarray:
    """The tool position p at ``q_home`` [m], shape (3,) (the DIA10: the paper's p0)."""
    return tool_pose(robot).translation.copy()


def _check(approach: str, human_speed: float) -> float:
    if approach not in TOOL_APPROACHES:
        raise InvalidParameterError(
            f"approach must be one of {', '.join(TOOL_APPROACHES)}, got {approach!r}"
        )
    return positive(human_speed, "human_speed")


def _default_distance(approach: str, p: np.ndarray) -> float:
    r = float(np.hypot(p[0], p[1]))
    return {"walk_across": p[0] + _ACROSS_AHEAD, "walk_at": r + 0.3, "reach": r + 0.55}[approach]


def _motion(approach: str, speed: float, distance: float, p: np.ndarray) -> Any:
    from ..scene import KeyframedWalk
    from ..scene.walk_and_reach import WalkAndReach

    if approach == "walk_across":
        y0, y1 = p[1] + _ACROSS_FROM, p[1] + _ACROSS_TO
        t1 = (y1 - y0) / speed
        return KeyframedWalk([(0.0, distance, y0), (t1, distance, y1), (t1 + 1.0, distance, y1)])
    beta = float(np.arctan2(p[1], p[0]))
    e = np.array([np.cos(beta), np.sin(beta)])
    near, far = distance * e, (distance + _APPROACH_FROM) * e
    walk = _APPROACH_FROM / speed
    if approach == "walk_at":
        return KeyframedWalk(
            [(0.0, *far), (walk, *near), (walk + _STAND_AT, *near), (2 * walk + _STAND_AT, *far)]
        )
    return WalkAndReach(far=far, near=near, walk_time=walk, reach_time=_REACH_TIME,
                        elevation=reach_elevation(p[2]), pause=0.0)  # fmt: skip


def tool_approach_duration(approach: str, human_speed: float) -> float:
    """The default duration of :func:`tool_approach` [s] (module docstring)."""
    speed = _check(approach, human_speed)
    if approach == "walk_across":
        return (_ACROSS_TO - _ACROSS_FROM) / speed + 4.0
    hold = _STAND_AT if approach == "walk_at" else _REACH_TIME
    return 2 * _APPROACH_FROM / speed + hold + 2.0


def tool_approach(
    robot: Robot,
    approach: str = "walk_across",
    *,
    human_speed: float = 0.5,
    crossing_distance: float | None = None,
    duration_s: float | None = None,
    resolution: str = "320x240",
    **timing: Any,
) -> Scenario:
    """A person coming to the tool (module docstring) as a :class:`Scenario`.

    Args:
        robot: The robot.
        approach: ``walk_across``, ``walk_at`` or ``reach``.
        human_speed: V [m/s].
        crossing_distance: X [m]: the walk-across line x = X, or the distance from the base
            where the person stops (default per approach, module docstring).
        duration_s: Simulated time [s] (default :func:`tool_approach_duration`).
        resolution, timing: The Kinect's resolution and the :class:`~hrica.scenarios.Timing`
            keywords, as for :func:`~hrica.scenarios.experiment`.

    Raises:
        InvalidParameterError: an unknown approach, a speed or distance that is not > 0.
    """
    speed = _check(approach, human_speed)
    p = tool_point(robot)
    distance = (
        _default_distance(approach, p)
        if crossing_distance is None
        else positive(crossing_distance, "crossing_distance")
    )
    duration = tool_approach_duration(approach, speed) if duration_s is None else duration_s
    base = experiment(1, robot, duration_s=float(duration), human=False, resolution=resolution,
                      **timing)  # fmt: skip
    return base.with_(
        people=(_motion(approach, speed, distance, p),),
        name=f"experiment 3 ({approach}, {speed:g} m/s, {distance:.2f} m)",
    )
