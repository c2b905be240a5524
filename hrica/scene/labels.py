"""Per-pixel ground-truth labels of the synthetic Kinect."""

from __future__ import annotations

__all__ = ["ENVIRONMENT", "HUMAN", "LABEL_NAMES", "NONE", "ROBOT"]

#: No surface hit (or dropped by the sensor model).
NONE = 0
#: A surface of the robot's own collision capsules.
ROBOT = 1
#: A surface of a human's body capsules.
HUMAN = 2
#: Floor, walls, table, boxes.
ENVIRONMENT = 3

#: Label value → name.
LABEL_NAMES = {NONE: "none", ROBOT: "robot", HUMAN: "human", ENVIRONMENT: "environment"}
