r"""Unit quaternions ``q = [q_s, q_v]`` (scalar first), as in paper §III.

``pin.Quaternion.coeffs()`` is ``[x, y, z, w]``; these helpers convert at the boundary.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "quaternion_conjugate",
    "quaternion_from_rotation",
    "quaternion_product",
    "rotation_from_quaternion",
]


def quaternion_product(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    r"""Quaternion product, shape (4,).

    a ∗ b = [a_s b_s − a_vᵀ b_v, a_s b_v + b_s a_v + a_v × b_v].
    """
    a0, a1, a2, a3 = (float(x) for x in a)  # scalar arithmetic: np.cross costs ~20 µs
    b0, b1, b2, b3 = (float(x) for x in b)
    return np.array(
        [
            a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3,
            a0 * b1 + b0 * a1 + a2 * b3 - a3 * b2,
            a0 * b2 + b0 * a2 + a3 * b1 - a1 * b3,
            a0 * b3 + b0 * a3 + a1 * b2 - a2 * b1,
        ]
    )


def quaternion_conjugate(q: ArrayLike) -> NDArray[np.float64]:
    """q⁻¹ = [q_s, −q_v] for a unit quaternion, shape (4,)."""
    q = np.asarray(q, dtype=float)
    return np.array([q[0], -q[1], -q[2], -q[3]])


def quaternion_from_rotation(R: ArrayLike) -> NDArray[np.float64]:
    """Unit quaternion [q_s, q_v] of a rotation matrix, with q_s ≥ 0, shape (4,)."""
    x, y, z, w = pin.Quaternion(np.asarray(R, dtype=float)).coeffs()
    q = np.array([w, x, y, z])
    return -q if w < 0 else q


def rotation_from_quaternion(q: ArrayLike) -> NDArray[np.float64]:
    """Rotation matrix of a unit quaternion [q_s, q_v], shape (3, 3)."""
    q = np.asarray(q, dtype=float)
    return pin.Quaternion(q[0], q[1], q[2], q[3]).toRotationMatrix()
