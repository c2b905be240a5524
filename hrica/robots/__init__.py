"""Robot models: the DIA10 of the paper, the arms of example-robot-data, any URDF."""

from .capsules import Capsule, CapsuleFit, capsulize, mesh_to_capsules
from .dia10 import DIA10_P0_CONFIGURATION, Dia10Geometry, dia10_srdf, dia10_urdf, write_dia10_files
from .registry import (
    DEFAULT_RIGHT_ARM_POSTURE,
    RobotSpec,
    available_robots,
    is_robot_path,
    load_robot,
)
from .robot import Robot
from .urdf import load_robot_file, load_urdf, resolve_mesh

__all__ = [
    "DEFAULT_RIGHT_ARM_POSTURE",
    "DIA10_P0_CONFIGURATION",
    "Capsule",
    "CapsuleFit",
    "Dia10Geometry",
    "Robot",
    "RobotSpec",
    "available_robots",
    "capsulize",
    "dia10_srdf",
    "dia10_urdf",
    "is_robot_path",
    "load_robot",
    "load_robot_file",
    "load_urdf",
    "mesh_to_capsules",
    "resolve_mesh",
    "write_dia10_files",
]
