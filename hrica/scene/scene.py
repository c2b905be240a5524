"""A synthetic workplace: environment primitives, the robot at a configuration, people."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..robots.capsules import Capsule
from ..robots.robot import Robot
from ..state import RobotState
from .labels import ENVIRONMENT
from .motions import HumanMotion, WalkToward
from .primitives import Box, Plane, Primitive, SceneCapsule

__all__ = ["Scene", "paper_environment"]


def paper_environment() -> list[Primitive]:
    """Floor (z = 0), a wall 1 m behind the robot and a table with a box on its right side."""
    return [
        Plane(np.array([0.0, 0.0, 1.0]), 0.0, "floor", ENVIRONMENT),
        Plane(np.array([1.0, 0.0, 0.0]), -1.0, "back wall", ENVIRONMENT),
        Box.from_bounds((0.35, -1.3, 0.0), (1.05, -0.75, 0.74), "table"),
        Box.from_bounds((0.55, -1.1, 0.74), (0.8, -0.9, 0.94), "box on table"),
    ]


class Scene:
    """Everything a synthetic depth camera can see.

    Args:
        robot: The robot (its collision capsules are rendered with label ROBOT), or ``None``.
        environment: Static primitives (label ENVIRONMENT, or as they are set).
        humans: People moving as functions of time (label HUMAN).
    """

    def __init__(
        self,
        robot: Robot | None = None,
        environment: Sequence[Primitive] = (),
        humans: Sequence[HumanMotion] = (),
    ) -> None:
        self.robot = robot
        self.state = RobotState(robot) if robot is not None else None
        self.environment = list(environment)
        self.humans = list(humans)

    @classmethod
    def paper(
        cls, robot: Robot | None = None, humans: Sequence[HumanMotion] | None = None
    ) -> Scene:
        """The paper's setup: the robot, the room of :func:`paper_environment`, one person
        walking toward the robot (:class:`WalkToward`) unless ``humans`` is given."""
        return cls(robot, paper_environment(), [WalkToward()] if humans is None else humans)

    def robot_capsules(self, q: ArrayLike | None = None) -> list[Capsule]:
        """The robot's collision capsules at ``q`` (default q_home); [] without a robot."""
        if self.state is None:
            return []
        self.state.update(self.state.robot.q_home if q is None else q)
        return self.state.capsules()

    def human_capsules(self, t: float) -> list[list[Capsule]]:
        """Ground-truth body capsules of every person at time ``t``."""
        return [h.capsules(t) for h in self.humans]

    def primitives(
        self, t: float, q: ArrayLike | None = None
    ) -> tuple[list[Primitive], NDArray[np.float64]]:
        """All primitives at time ``t`` with the robot at ``q``; also the q used."""
        prims: list[Primitive] = [
            SceneCapsule.robot(c.a, c.b, c.radius, c.name) for c in self.robot_capsules(q)
        ]
        qq = self.state.q.copy() if self.state is not None else np.zeros(0)
        for k, caps in enumerate(self.human_capsules(t)):
            prims += [SceneCapsule.human(c.a, c.b, c.radius, f"human{k}/{c.name}") for c in caps]
        prims += self.environment
        return prims, qq
