"""Errors of the avoidance subpackage."""

from __future__ import annotations

from ..exceptions import HricaError

__all__ = ["DistanceComputationError"]


class DistanceComputationError(HricaError, RuntimeError):
    """A link–obstacle distance that could not be computed (a Coal failure, wrapped).

    Attributes:
        link: Name of the robot collision object.
        obstacle: Label of the obstacle.
    """

    def __init__(self, message: str, link: str = "", obstacle: str = "") -> None:
        self.link = link
        self.obstacle = obstacle
        super().__init__(message)
