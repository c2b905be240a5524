"""hrica: human-robot interaction collision avoidance for redundant arms.

An implementation of Leite et al., *Control and Obstacle Collision Avoidance Method applied
to Human-robot Interaction* (ARSO 2015), with Pinocchio kinematics, exact Coal distances and
a MeshCat view.

The names a control loop needs are here: the robots and their state, the references r(t),
the obstacles, the two controllers (:class:`KinematicController` of §III,
:class:`AvoidanceController` of §III–IV) and the safety layer around them.
"""

from importlib import import_module
from importlib.metadata import PackageNotFoundError, version
from typing import TYPE_CHECKING, Any

from .exceptions import (
    ConfigurationError,
    DepthFrameError,
    HricaError,
    HricaWarning,
    InvalidFrameError,
    InvalidParameterError,
    InvalidReferenceError,
    ModelLoadError,
    UnknownRobotError,
)
from .robots import Capsule, Robot, available_robots, load_robot
from .state import RobotState

if TYPE_CHECKING:
    from .control import AvoidanceController, AvoidanceStep, ControlResult, KinematicController
    from .obstacles import Obstacle
    from .references import ConstantPose, ReferenceSample, WaypointPath
    from .safety import SafeStep, SafetyLayer

#: Names imported on first use (``import hrica`` stays light; no import circle).
_LAZY = {
    "AvoidanceController": "control",
    "AvoidanceStep": "control",
    "ConstantPose": "references",
    "ControlResult": "control",
    "KinematicController": "control",
    "Obstacle": "obstacles",
    "ReferenceSample": "references",
    "SafeStep": "safety",
    "SafetyLayer": "safety",
    "WaypointPath": "references",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'hrica' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


try:
    __version__ = version("hrica")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = [
    "AvoidanceController",
    "AvoidanceStep",
    "Capsule",
    "ConfigurationError",
    "ConstantPose",
    "ControlResult",
    "DepthFrameError",
    "HricaError",
    "HricaWarning",
    "InvalidFrameError",
    "InvalidParameterError",
    "InvalidReferenceError",
    "KinematicController",
    "ModelLoadError",
    "Obstacle",
    "ReferenceSample",
    "Robot",
    "RobotState",
    "SafeStep",
    "SafetyLayer",
    "UnknownRobotError",
    "WaypointPath",
    "__version__",
    "available_robots",
    "load_robot",
]
