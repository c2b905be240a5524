r"""Joint deceleration limits and the stop ramp that respects them.

The DIA10 has no published stopping data (ISO 10218-1 Annex B). We choose a **stop time from
full speed** T_stop = 0.25 s for every joint, i.e. a joint deceleration limit

.. math:: a_i = \dot\theta_{i,max} / T_{stop}

(170 °/s → 11.9 rad/s² for the DIA10's S–U joints), a typical category-1 stop of a small
industrial arm. :class:`CommandRamp` limits the change of the command per period uniformly,

.. math::
    u_k = u_{k-1} + \beta (u^\star - u_{k-1}), \qquad
    \beta = \min\bigl(1, \min_i a_i\,\Delta t / |u^\star_i - u_{k-1,i}|\bigr),

so a stop (u* = 0) keeps the direction of the motion and decays linearly: every joint reaches
zero at the same time T_s = max_i |u_i| / a_i, and a point moving at v along the stop travels
v T_s / 2 — the stopping distance S_s of the SSM layer (first order in the motion).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_vector, positive
from ..exceptions import InvalidParameterError
from ..robots.robot import Robot

__all__ = ["DEFAULT_STOP_TIME_S", "CommandRamp", "deceleration_limits", "stopping_time"]

#: Chosen stop time of every joint from its full speed [s] (the DIA10 publishes none).
DEFAULT_STOP_TIME_S = 0.25


def deceleration_limits(robot: Robot, stop_time: float = DEFAULT_STOP_TIME_S) -> NDArray:
    """a_i = θ̇_max,i / T_stop, shape (n,) [rad/s²].

    Raises:
        InvalidParameterError: ``stop_time`` ≤ 0 or not finite.
    """
    return robot.velocity_limit / positive(stop_time, "stop_time")


def stopping_time(u: ArrayLike, deceleration: ArrayLike) -> float:
    """T_s = max_i |u_i| / a_i [s]: the time a uniform ramp takes to stop command ``u``."""
    u = np.asarray(u, dtype=float)
    return float(np.max(np.abs(u) / np.asarray(deceleration, dtype=float))) if u.size else 0.0


class CommandRamp:
    """Rate limit of the joint command: |u_k − u_{k−1}| ≤ a Δt per joint, direction kept.

    Args:
        deceleration: a, shape (n,) [rad/s²] (> 0; ``inf``: no limit), e.g.
            :func:`deceleration_limits`.
        dt: Control period Δt [s].
        u0: Initial command, shape (n,) (default zero: the robot starts at rest).

    Raises:
        InvalidParameterError: a ≤ 0 or Δt ≤ 0.
        ConfigurationError: ``u0`` of the wrong size.
    """

    def __init__(self, deceleration: ArrayLike, dt: float, u0: ArrayLike | None = None) -> None:
        a = np.asarray(deceleration, dtype=float)
        if a.ndim != 1 or np.any(np.isnan(a)) or np.any(a <= 0):
            raise InvalidParameterError(
                "deceleration limits must be a vector > 0 [rad/s²] (inf: no limit), "
                f"got {a.tolist()}"
            )
        self.deceleration = a
        self.dt = positive(dt, "dt")
        self._step = a * self.dt
        self.u = np.zeros_like(a) if u0 is None else as_vector(u0, a.size, "u0").copy()

    def reset(self, u: ArrayLike | None = None) -> None:
        """Set the last command (default zero)."""
        self.u = (
            np.zeros_like(self.deceleration)
            if u is None
            else as_vector(u, self.u.size, "u", InvalidParameterError)
        )

    def __call__(self, target: ArrayLike) -> NDArray[np.float64]:
        """The next command toward ``target``, shape (n,) [rad/s]; stores it as the last one."""
        target = np.asarray(target, dtype=float)
        delta = target - self.u
        big = np.abs(delta)
        with np.errstate(divide="ignore", over="ignore"):
            ratio = np.where(big > 0, self._step / np.where(big > 0, big, 1.0), np.inf)
        beta = min(1.0, float(ratio.min())) if ratio.size else 1.0
        self.u = self.u + beta * delta if beta < 1.0 else target.copy()
        return self.u.copy()

    def stop_duration(self) -> float:
        """Time to bring the last command to zero, T_s = max_i |u_i| / a_i [s]."""
        return stopping_time(self.u, self.deceleration)
