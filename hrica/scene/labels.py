"""Per-pixel ground-truth labels of the synthetic Kinect: which surface a pixel sees.

Not to be confused with :class:`~hrica.perception.PointFate`, what the perception decided
for a point: ``PixelLabel.ROBOT`` is the truth "this pixel sees the robot",
``PointFate.ROBOT_REMOVED`` the self-filter's decision.
"""

from __future__ import annotations

from enum import IntEnum

__all__ = ["ENVIRONMENT", "HUMAN", "LABEL_NAMES", "NONE", "ROBOT", "PixelLabel"]


class PixelLabel(IntEnum):
    """The surface a pixel sees (:attr:`hrica.scene.SyntheticFrame.labels`, uint8)."""

    #: No surface hit (or dropped by the sensor model).
    NONE = 0
    #: A surface of the robot's own collision capsules.
    ROBOT = 1
    #: A surface of a human's body capsules.
    HUMAN = 2
    #: Floor, walls, table, boxes.
    ENVIRONMENT = 3


NONE, ROBOT, HUMAN, ENVIRONMENT = PixelLabel

#: Label value → name.
LABEL_NAMES = {label: label.name.lower() for label in PixelLabel}
