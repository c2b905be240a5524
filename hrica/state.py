r"""The robot state: model + data + q, with one :meth:`RobotState.update`.

Modelled on pink's ``Configuration``: the state owns its ``pin.Data`` and
``pin.GeometryData``; :meth:`RobotState.update` runs forward kinematics, the joint Jacobians,
frame and geometry placements once, and every accessor afterwards only reads.

Conventions (paper §III): the geometric Jacobian ``J (6, n)`` maps θ̇ to ``v = [ṗ; ω]``
(linear rows first) in the base frame at the frame origin (Pinocchio's
``LOCAL_WORLD_ALIGNED``); the unit quaternion is ``q = [q_s, q_v]`` (scalar first), whereas
``pin.Quaternion.coeffs()`` is ``[x, y, z, w]``.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from ._validation import as_vector
from .robots.capsules import Capsule, segment_of
from .robots.robot import Robot

__all__ = ["RobotState", "skew"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Skew-symmetric matrix Q(v) with Q(v) w = v × w (paper eq 3), shape (3, 3)."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class RobotState:
    """Kinematic state of a :class:`~hrica.Robot` at a configuration θ.

    Args:
        robot: The robot (from :func:`hrica.load_robot`).
        q: Initial configuration θ, shape (n,) [rad]; defaults to ``robot.q_home``.
    """

    def __init__(self, robot: Robot, q: ArrayLike | None = None) -> None:
        self.robot = robot
        self.model: pin.Model = robot.model
        self.data: pin.Data = robot.model.createData()
        self.collision_data = pin.GeometryData(robot.collision_model)
        self._ee_id = robot.frame_id(robot.ee_frame)
        self._q = np.zeros(robot.nq)
        self._shape = (robot.nq,)
        self.update(robot.q_home if q is None else q)

    @property
    def q(self) -> NDArray[np.float64]:
        """Configuration θ of the last :meth:`update`, shape (n,) [rad] (read-only)."""
        return self._q

    @property
    def ee_frame_id(self) -> int:
        """Pinocchio frame index of the end effector ``robot.ee_frame``."""
        return self._ee_id

    @property
    def n(self) -> int:
        """Number of joints n."""
        return self.robot.nq

    def update(self, q: ArrayLike) -> None:
        """Set θ and run the kinematics: FK, joint Jacobians, frame and geometry placements.

        Raises:
            ConfigurationError: ``q`` has the wrong size or non-finite entries.
        """
        if not (
            type(q) is np.ndarray
            and q.shape == self._shape
            and q.dtype == np.float64
            and math.isfinite(q @ q)  # one BLAS call; inf/NaN (or |q| > 1e154) fail it
        ):
            q = as_vector(q, self.robot.nq, "q")
        self._q = q.copy()
        self._q.setflags(write=False)
        pin.computeJointJacobians(self.model, self.data, self._q)
        pin.updateFramePlacements(self.model, self.data)
        pin.updateGeometryPlacements(
            self.model, self.data, self.robot.collision_model, self.collision_data
        )

    # ----------------------------------------------------------------- end effector
    @property
    def ee_position(self) -> NDArray[np.float64]:
        """End-effector position p, shape (3,) [m]."""
        return self.data.oMf[self._ee_id].translation.copy()

    @property
    def ee_rotation(self) -> NDArray[np.float64]:
        """End-effector orientation R ∈ SO(3), shape (3, 3)."""
        return self.data.oMf[self._ee_id].rotation.copy()

    @property
    def ee_quaternion(self) -> NDArray[np.float64]:
        """End-effector unit quaternion q = [q_s, q_v], scalar first, shape (4,)."""
        x, y, z, w = pin.Quaternion(self.data.oMf[self._ee_id].rotation).coeffs()
        return np.array([w, x, y, z])

    def jacobian(self, frame: str | None = None) -> NDArray[np.float64]:
        """Geometric Jacobian J of a frame (default: the end effector), shape (6, n).

        Rows ``[J_p; J_o]``: linear velocity of the frame origin and angular velocity, both
        in the base frame (eq 4).
        """
        fid = self._ee_id if frame is None else self.robot.frame_id(frame)
        return pin.getFrameJacobian(self.model, self.data, fid, _LWA)

    def point_jacobian(self, joint: int, point: ArrayLike) -> NDArray[np.float64]:
        r"""Jacobian J_p of a point fixed to joint ``joint``'s body, shape (3, n).

        ``point`` is the point's current position in the base frame [m]; with the joint
        Jacobian ``[J_v; J_ω]`` at the joint origin o_j (LOCAL_WORLD_ALIGNED),
        ``J_p = J_v − Q(p − o_j) J_ω``. This is the Jacobian of a witness point, so that
        ∇η = J_pᵀ n.
        """
        p = np.asarray(point, dtype=float)
        jac = pin.getJointJacobian(self.model, self.data, joint, _LWA)
        r = p - self.data.oMi[joint].translation
        return jac[:3] - skew(r) @ jac[3:]

    # ------------------------------------------------------------------- geometry
    def geometry_placement(self, index: int) -> pin.SE3:
        """Placement of collision object ``index`` in the base frame (not a copy)."""
        return self.collision_data.oMg[index]

    def capsules(self) -> list[Capsule]:
        """The robot's collision capsules (and spheres) in the base frame.

        Other shapes (boxes) are left out; see ``robot.collision_model`` for all of them.
        """
        out = []
        for i, go in enumerate(self.robot.collision_model.geometryObjects):
            seg = segment_of(go.geometry, self.collision_data.oMg[i])
            if seg is not None:
                a, b, r = seg
                out.append(Capsule(go.name, int(go.parentJoint), i, a, b, r))
        return out
