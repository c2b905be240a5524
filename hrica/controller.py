"""Deprecated module: use ``from hrica import AvoidanceController`` (hrica.control.avoidance)."""

import warnings

from .control.avoidance import AvoidanceController, AvoidanceStep  # noqa: F401

warnings.warn(
    "hrica.controller is deprecated: use `from hrica import AvoidanceController, AvoidanceStep`",
    DeprecationWarning,
    stacklevel=2,
)
