"""Deprecated module: use ``from hrica import KinematicController`` (hrica.control.kinematic)."""

import warnings

from .kinematic import ControlResult, KinematicController  # noqa: F401

warnings.warn(
    "hrica.control.controller is deprecated: use `from hrica import KinematicController, "
    "ControlResult`",
    DeprecationWarning,
    stacklevel=2,
)
