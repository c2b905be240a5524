"""The workspace crop: points the robot cannot reach are dropped first (paper §V-B).

The workspace is a ball around the robot's first joint that contains every collision
capsule at every configuration, above a floor cut. It is found from the model by sampling
configurations (seeded, so it is deterministic) and padded: a point outside it cannot touch
the robot, so dropping it never removes a real obstacle of the arm. Points below
``floor_z`` are the (known) floor and are dropped too.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_vector, positive
from ..exceptions import InvalidParameterError
from ..robots.robot import Robot
from ..state import RobotState

__all__ = ["Workspace"]


@dataclass(frozen=True)
class Workspace:
    """A ball of the reachable space above the floor.

    Attributes:
        centre: Ball centre, shape (3,) [m], base frame.
        radius: Ball radius [m].
        floor_z: Points with z below it are dropped [m] (−inf keeps all).
    """

    centre: NDArray[np.float64]
    radius: float
    floor_z: float = 0.05

    def __post_init__(self) -> None:
        object.__setattr__(
            self, "centre", as_vector(self.centre, 3, "centre", InvalidParameterError)
        )
        object.__setattr__(self, "radius", positive(self.radius, "radius"))
        object.__setattr__(self, "floor_z", float(self.floor_z))

    @classmethod
    def of_robot(
        cls,
        robot: Robot,
        padding: float = 0.05,
        floor_z: float = 0.05,
        samples: int = 2000,
        seed: int = 0,
    ) -> Workspace:
        """The ball around the first joint's origin at q_home enclosing every capsule.

        ``samples`` seeded uniform configurations inside the joint limits (and q_home) are
        evaluated; the radius is the largest ‖capsule end − centre‖ + capsule radius, times
        1.02, plus ``padding`` [m].
        """
        padding = positive(padding, "padding", allow_zero=True)
        st = RobotState(robot)
        centre = st.data.oMi[1].translation.copy() if robot.model.njoints > 1 else np.zeros(3)
        rng = np.random.default_rng(seed)
        lo, hi = robot.lower, robot.upper
        lo = np.where(np.isfinite(lo), lo, -np.pi)
        hi = np.where(np.isfinite(hi), hi, np.pi)
        qs = [robot.q_home, *rng.uniform(lo, hi, (int(samples), robot.nq))]
        reach = 0.0
        for q in qs:
            st.update(q)
            for c in st.capsules():
                reach = max(
                    reach,
                    float(np.linalg.norm(c.a - centre)) + c.radius,
                    float(np.linalg.norm(c.b - centre)) + c.radius,
                )
        return cls(centre, 1.02 * reach + padding, floor_z)

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """True for points inside the ball and above the floor cut, shape (N,)."""
        p = np.asarray(points, dtype=np.float64)
        c = self.centre
        d2 = (p[:, 0] - c[0]) ** 2
        d2 += (p[:, 1] - c[1]) ** 2
        d2 += (p[:, 2] - c[2]) ** 2
        return (d2 <= self.radius * self.radius) & (p[:, 2] >= self.floor_z)
