"""Obstacle avoidance (paper §IV): link distances, the link potential field, EE repulsion."""

from .ee_repulsion import EERepulsionResult, EndEffectorRepulsion
from .errors import DistanceComputationError
from .link_distances import (
    DistanceMethod,
    LinkDistanceCalculator,
    LinkDistances,
    LinkInfo,
    link_distances,
)
from .link_field import LinkFieldResult, LinkPotentialField
from .potential import potential, potential_gradient_scale
from .repulsion import repulsion_magnitude
from .sphere_distance import SphereDistance

__all__ = [
    "DistanceComputationError",
    "DistanceMethod",
    "EERepulsionResult",
    "EndEffectorRepulsion",
    "LinkDistanceCalculator",
    "LinkDistances",
    "LinkFieldResult",
    "LinkInfo",
    "LinkPotentialField",
    "SphereDistance",
    "link_distances",
    "potential",
    "potential_gradient_scale",
    "repulsion_magnitude",
]
