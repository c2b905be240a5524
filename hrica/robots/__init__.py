"""Robot models: the DIA10 of the paper and the arms of example-robot-data."""

from .capsules import Capsule, capsulize
from .dia10 import DIA10_P0_CONFIGURATION, Dia10Geometry, dia10_srdf, dia10_urdf, write_dia10_files
from .registry import DEFAULT_RIGHT_ARM_POSTURE, available_robots, load_robot
from .robot import Robot

__all__ = [
    "DEFAULT_RIGHT_ARM_POSTURE",
    "DIA10_P0_CONFIGURATION",
    "Capsule",
    "Dia10Geometry",
    "Robot",
    "available_robots",
    "capsulize",
    "dia10_srdf",
    "dia10_urdf",
    "load_robot",
    "write_dia10_files",
]
