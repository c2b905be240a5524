"""The controllers of the paper and their formulas.

- :class:`KinematicController` (:mod:`~hrica.control.kinematic`, §III): weighted pseudo-inverse,
  pose laws, null space;
- :class:`AvoidanceController` (:mod:`~hrica.control.avoidance`, §III–IV): the kinematic
  controller with the link potential field and the end-effector repulsion.
"""

from .avoidance import AvoidanceController, AvoidanceStep
from .joint_limits import joint_limit_gradient, joint_limit_weights
from .kinematic import ControlResult, KinematicController
from .laws import null_space_term, orientation_error, orientation_law, position_error, position_law
from .pseudo_inverse import (
    WeightedPseudoInverse,
    damped_weighted_pseudo_inverse,
    weighted_pseudo_inverse,
)
from .quaternion import (
    quaternion_conjugate,
    quaternion_from_rotation,
    quaternion_product,
    rotation_from_quaternion,
)
from .velocity_limits import LimitedCommand, limit_command

__all__ = [
    "AvoidanceController",
    "AvoidanceStep",
    "ControlResult",
    "KinematicController",
    "LimitedCommand",
    "WeightedPseudoInverse",
    "damped_weighted_pseudo_inverse",
    "joint_limit_gradient",
    "joint_limit_weights",
    "limit_command",
    "null_space_term",
    "orientation_error",
    "orientation_law",
    "position_error",
    "position_law",
    "quaternion_conjugate",
    "quaternion_from_rotation",
    "quaternion_product",
    "rotation_from_quaternion",
    "weighted_pseudo_inverse",
]
