r"""A velocity-controlled robot, θ̇ = u (paper eq 1), integrated on the manifold."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._validation import as_vector, positive
from ..robots.robot import Robot

__all__ = ["SimulatedRobot"]


class SimulatedRobot:
    r"""The kinematic robot of eq 1 at a fixed period.

    Each :meth:`step` applies u for ``dt``: θ ← integrate(θ, u·dt) (``pin.integrate``). Like a
    real drive it saturates each joint speed at its limit and stops a joint at its mechanical
    limit (a hard stop, counted in :attr:`hard_stops`).

    Args:
        robot: The robot.
        q0: Initial configuration, shape (n,) [rad] (default ``robot.q_home``).
        dt: Period [s] (default 1/500 s, the paper's 500 Hz).
    """

    def __init__(self, robot: Robot, q0: ArrayLike | None = None, dt: float = 1.0 / 500.0) -> None:
        self.robot = robot
        self.dt = positive(dt, "dt")
        self._q = as_vector(robot.q_home if q0 is None else q0, robot.nq, "q0").copy()
        self._qdot = np.zeros(robot.nv)
        self.t = 0.0
        self.hard_stops = 0
        self._lo, self._hi, self._vmax = robot.lower, robot.upper, robot.velocity_limit

    @property
    def q(self) -> NDArray[np.float64]:
        """Measured joint angles θ, shape (n,) [rad] (a copy)."""
        return self._q.copy()

    @property
    def qdot(self) -> NDArray[np.float64]:
        """Joint velocities applied in the last step, shape (n,) [rad/s] (a copy)."""
        return self._qdot.copy()

    def step(self, u: ArrayLike) -> NDArray[np.float64]:
        """Apply u [rad/s], shape (n,), for one period; return the new θ."""
        u = as_vector(u, self.robot.nv, "u")
        u = np.clip(u, -self._vmax, self._vmax)
        q = pin.integrate(self.robot.model, self._q, u * self.dt)
        out = (q < self._lo) | (q > self._hi)
        if np.any(out):
            self.hard_stops += int(out.sum())
            q = np.clip(q, self._lo, self._hi)
        self._qdot = (q - self._q) / self.dt
        self._q = q
        self.t += self.dt
        return self.q
