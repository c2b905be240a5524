"""Reference generators r(t) for the end effector (paper §II)."""

from .constant_pose import ConstantPose, unit_quaternion
from .sample import ReferenceSample
from .waypoint_path import WaypointPath, rectangle_waypoints

__all__ = [
    "ConstantPose",
    "ReferenceSample",
    "WaypointPath",
    "rectangle_waypoints",
    "unit_quaternion",
]
