"""Deprecated module: the full controller is :mod:`hrica.control.avoidance`.

Use ``from hrica import AvoidanceController`` (or ``from hrica.control import ...``).
"""

import warnings

from .control.avoidance import AvoidanceController, AvoidanceStep

__all__ = ["AvoidanceController", "AvoidanceStep"]

warnings.warn(
    "hrica.controller is deprecated: use `from hrica import AvoidanceController, AvoidanceStep` "
    "(defined in hrica.control.avoidance)",
    DeprecationWarning,
    stacklevel=2,
)
