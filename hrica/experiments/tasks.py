"""The tasks of the paper's two experiments (§VI): now :mod:`hrica.scenarios.paper`."""

from ..scenarios.paper import (
    CAMERA_TARGET,
    P0,
    R0,
    experiment_camera,
    experiment_human,
    experiment_reference,
    experiment_start,
)

__all__ = [
    "CAMERA_TARGET",
    "P0",
    "R0",
    "experiment_camera",
    "experiment_human",
    "experiment_reference",
    "experiment_start",
]
