"""The workspace crop: points the robot cannot reach are dropped first (paper §V-B).

The workspace is a ball around the robot's first joint that contains every collision
capsule at every configuration, above a floor cut. Its radius is a bound from the kinematic
chain (triangle inequality), padded: a point outside it cannot touch the robot, so dropping
it never removes a real obstacle of the arm. Points below
``floor_z`` are the (known) floor and are dropped too.

Caveat of the paper's padding (5 cm, :class:`~hrica.perception.Perception`'s default with
occlusion off): "cannot touch" is not "cannot matter". A point up to η_lim beyond the reach
can still be within the range of influence of a link near the ball's surface, and the
repulsion (eqs 15–16), the dampers and the SSM would have reacted to it. In the walk-across
of issue 13 (a person at x = 1.15 m in front of the DIA10) the whole person is cropped while
0.17 m from the forearm. The paper profile keeps this crop, so that its published numbers do
not change; ``Workspace.of_robot(robot, padding=eta_lim)`` (what ``occlusion=True`` uses)
keeps every point that can be within η_lim of the arm.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import fast
from .._validation import as_vector, positive
from ..exceptions import InvalidParameterError
from ..robots.robot import Robot
from ..state import RobotState
from . import _kernels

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
    def of_robot(cls, robot: Robot, padding: float = 0.05, floor_z: float = 0.05) -> Workspace:
        """The ball around the first joint's origin that encloses every collision capsule.

        For revolute joints the radius is a bound by the triangle inequality along the
        kinematic chain: a point fixed to joint j's body is at most
        ρ_j + ‖offset in the joint frame‖ from the centre, with ρ_j = ρ_parent + ‖t_j‖ (t_j the
        joint's placement in its parent), ρ = 0 at the first joint and ‖origin − centre‖ for
        other joints on the universe. Plus each capsule's radius and ``padding`` [m].

        Raises:
            InvalidParameterError: a joint that is not revolute (the bound needs them).
        """
        padding = positive(padding, "padding", allow_zero=True)
        model = robot.model
        st = RobotState(robot)
        centre = st.data.oMi[1].translation.copy() if model.njoints > 1 else np.zeros(3)
        rho = np.zeros(model.njoints)
        for j in range(1, model.njoints):
            short = model.joints[j].shortname()
            if not short.startswith(("JointModelR", "JointModelRevolute")):
                raise InvalidParameterError(
                    f"Workspace.of_robot needs revolute joints; {model.names[j]!r} is {short}"
                )
            parent = model.parents[j]
            if parent == 0:
                rho[j] = float(np.linalg.norm(st.data.oMi[j].translation - centre))
            else:
                rho[j] = rho[parent] + float(np.linalg.norm(model.jointPlacements[j].translation))
        reach = 0.0
        for c in st.capsules():
            M = st.data.oMi[c.joint]
            for end in (c.a, c.b):
                local = M.rotation.T @ (end - M.translation)
                reach = max(reach, rho[c.joint] + float(np.linalg.norm(local)) + c.radius)
        return cls(centre, reach + padding, floor_z)

    def indices(self, points: NDArray[np.float64]) -> NDArray[np.int64]:
        """Indices of the points inside (the same as ``flatnonzero(contains(points))``)."""
        if fast.enabled() and len(points):
            pts = np.ascontiguousarray(points, dtype=np.float64)
            return _kernels.ball_indices(pts, self.centre, self.radius**2, self.floor_z)
        return np.flatnonzero(self.contains(points))

    def contains(self, points: ArrayLike) -> NDArray[np.bool_]:
        """True for points inside the ball and above the floor cut, shape (N,)."""
        p = np.asarray(points, dtype=np.float64)
        c = self.centre
        d2 = (p[:, 0] - c[0]) ** 2
        d2 += (p[:, 1] - c[1]) ** 2
        d2 += (p[:, 2] - c[2]) ** 2
        return (d2 <= self.radius * self.radius) & (p[:, 2] >= self.floor_z)
