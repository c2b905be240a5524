"""What became of each back-projected point: one enum for the pipeline and the viewer."""

from __future__ import annotations

from enum import IntEnum

__all__ = ["PointFate"]


class PointFate(IntEnum):
    """The fate of a point of the cloud (:attr:`hrica.perception.PerceptionResult.fate`).

    The viewer (:func:`hrica.viz.split_cloud`) labels a point kept as obstacle with its cluster
    id ≥ 0 and a rejected point with −fate (:func:`hrica.viz.cloud_labels`).
    """

    #: In an obstacle cluster O_k.
    KEPT = 0
    #: Removed as the robot's own body (the self-filter, §V step 6).
    ROBOT_REMOVED = 1
    #: Outside the workspace (or under the floor cut).
    OUTSIDE_WORKSPACE = 2
    #: Farther than the influence range η_lim from the robot.
    OUTSIDE_INFLUENCE = 3
    #: In a cluster too small to be an obstacle.
    NOISE = 4
    #: At or behind the camera's static background (:mod:`hrica.perception.background`).
    BACKGROUND = 5
