"""What a reference gives the controller at one instant."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["ReferenceSample"]


class ReferenceSample(NamedTuple):
    """Desired end-effector motion at time t.

    Attributes:
        p_d: Desired position p_d(t), shape (3,) [m].
        pdot_d: Desired linear velocity ṗ_d(t), shape (3,) [m/s].
        q_d: Desired unit quaternion [q_s, q_v], shape (4,).
        omega_d: Desired angular velocity ω_d, shape (3,) [rad/s].
    """

    p_d: NDArray[np.float64]
    pdot_d: NDArray[np.float64]
    q_d: NDArray[np.float64]
    omega_d: NDArray[np.float64]
