"""A constant end-effector pose: the regulation task of Experiment 1."""

from __future__ import annotations

import warnings

import numpy as np
from numpy.typing import ArrayLike

from .._validation import as_vector
from ..control.quaternion import quaternion_from_rotation
from ..exceptions import InvalidReferenceError
from .sample import ReferenceSample

__all__ = ["ConstantPose", "unit_quaternion"]


def unit_quaternion(q: ArrayLike, name: str = "quaternion") -> np.ndarray:
    """Validate ``[q_s, q_v]``: finite, non-zero; normalised with a warning if ‖q‖ ≠ 1 (> 1e-6).

    Raises:
        InvalidReferenceError: non-finite entries or a (near-)zero norm.
    """
    q = as_vector(q, 4, name, InvalidReferenceError)
    big = float(np.abs(q).max())
    norm = big * float(np.linalg.norm(q / big)) if big > 1e150 else float(np.linalg.norm(q))
    if norm < 1e-9:
        raise InvalidReferenceError(f"{name} has zero norm; a unit quaternion [q_s, q_v] is needed")
    if abs(norm - 1.0) > 1e-6:
        warnings.warn(f"{name} had norm {norm:.6g}; normalised to a unit quaternion", stacklevel=3)
    return q / big / (norm / big) if big > 1e150 else q / norm  # ‖q‖ may overflow (1e300)


class ConstantPose:
    """p_d(t) = p_d, ṗ_d = 0, constant orientation R_d, ω_d = 0.

    Args:
        position: p_d, shape (3,) [m].
        rotation: R_d, shape (3, 3) (default I), or give ``quaternion`` [q_s, q_v] instead.
        quaternion: q_d, shape (4,); normalised with a warning if not unit.

    Raises:
        InvalidReferenceError: non-finite values, a non-rotation matrix or a zero quaternion.
    """

    def __init__(
        self,
        position: ArrayLike,
        rotation: ArrayLike | None = None,
        quaternion: ArrayLike | None = None,
    ) -> None:
        p = as_vector(position, 3, "position", InvalidReferenceError)
        if rotation is not None and quaternion is not None:
            raise InvalidReferenceError("give rotation or quaternion, not both")
        if quaternion is not None:
            q = unit_quaternion(quaternion, "quaternion")
        else:
            R = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
            if R.shape != (3, 3) or not np.all(np.isfinite(R)):
                raise InvalidReferenceError(f"rotation must be a finite (3, 3) matrix, got {R!r}")
            if np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0:
                raise InvalidReferenceError(
                    "rotation is not a rotation matrix (RRᵀ ≠ I or det < 0)"
                )
            q = quaternion_from_rotation(R)
        self._sample = ReferenceSample(p, np.zeros(3), q, np.zeros(3))

    def sample(self, t: float) -> ReferenceSample:
        """The reference at time ``t`` [s] (the same for all t)."""
        return self._sample
