"""hrica: human-robot interaction collision avoidance for redundant arms.

An implementation of Leite et al., *Control and Obstacle Collision Avoidance Method applied
to Human-robot Interaction* (ARSO 2015), with Pinocchio kinematics, exact Coal distances and
a MeshCat view.
"""

from importlib.metadata import PackageNotFoundError, version

from .exceptions import (
    ConfigurationError,
    DepthFrameError,
    HricaError,
    InvalidFrameError,
    InvalidParameterError,
    InvalidReferenceError,
    ModelLoadError,
    UnknownRobotError,
)
from .robots import Capsule, Robot, available_robots, load_robot
from .state import RobotState

try:
    __version__ = version("hrica")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0+unknown"

__all__ = [
    "Capsule",
    "ConfigurationError",
    "DepthFrameError",
    "HricaError",
    "InvalidFrameError",
    "InvalidParameterError",
    "InvalidReferenceError",
    "ModelLoadError",
    "Robot",
    "RobotState",
    "UnknownRobotError",
    "__version__",
    "available_robots",
    "load_robot",
]
