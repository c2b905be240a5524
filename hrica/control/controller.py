"""Deprecated module: the kinematic controller is :mod:`hrica.control.kinematic`.

Use ``from hrica import KinematicController`` (or ``from hrica.control import ...``).
"""

import warnings

from .kinematic import ControlResult, KinematicController

__all__ = ["ControlResult", "KinematicController"]

warnings.warn(
    "hrica.control.controller is deprecated: use `from hrica import KinematicController, "
    "ControlResult` (defined in hrica.control.kinematic)",
    DeprecationWarning,
    stacklevel=2,
)
