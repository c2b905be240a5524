r"""Camera extrinsics from one depth frame of the robot: point-to-capsule ICP.

The robot stands at a known configuration θ, so its collision capsules (a_i, b_i, r_i) are
known in the base frame. A depth frame back-projects to points p_d,k in the camera frame
(eq 23); at the pose T = (R, t) they are p_k = R p_d,k + t in the base frame (eq 24). The
distance of p_k to capsule i is

.. math::
    e_{k,i} = \lVert p_k - s_{k,i} \rVert - r_i,

s_{k,i} the closest point of segment a_i b_i, with gradient n_k = (p_k − s_k)/‖p_k − s_k‖
(the outward normal). Each iteration associates every point with its nearest capsule, keeps
the points with |e_k| below a threshold that shrinks from ``start_threshold`` to
``final_threshold`` (the points of the floor, walls and people drop out as the pose
improves), and takes one Gauss–Newton step on Σ w_k e_k² with Tukey weights
w_k = (1 − (e_k/τ)²)², for the pose increment (δt, δθ) applied about the inliers' centroid c̄:

.. math::
    \frac{\partial e_k}{\partial (\delta t, \delta\theta)} = [\,n_k^T,\ ((p_k - \bar c)
    \times n_k)^T\,], \qquad R \leftarrow \exp(\delta\theta) R,\quad
    t \leftarrow \exp(\delta\theta)(t - \bar c) + \bar c + \delta t.

The residual reported is the RMS of e_k over the final inliers [m].
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._validation import positive
from ..exceptions import HricaError
from ..perception.camera import DepthCamera
from ..robots.robot import Robot
from ..state import RobotState

__all__ = ["CalibrationError", "CalibrationResult", "calibrate_camera", "capsule_residuals"]


class CalibrationError(HricaError, ValueError):
    """The frame does not show enough of the robot to fix the camera pose."""


class CalibrationResult(NamedTuple):
    """The camera pose found by :func:`calibrate_camera`.

    Attributes:
        pose: T_base_camera.
        residual_rms: RMS point-to-capsule distance of the inliers [m].
        inliers: Points used in the last iteration.
        points: Valid points of the frame.
        iterations: Gauss–Newton steps taken.
        correction: T_initial⁻¹ · T_found (how far the pose moved).
        converged: The last step was below 1 µm / 1 µrad.
    """

    pose: pin.SE3
    residual_rms: float
    inliers: int
    points: int
    iterations: int
    correction: pin.SE3
    converged: bool

    @property
    def correction_m(self) -> float:
        """Translation of the correction [m]."""
        return float(np.linalg.norm(self.correction.translation))

    @property
    def correction_deg(self) -> float:
        """Rotation angle of the correction [deg]."""
        return float(np.rad2deg(np.linalg.norm(pin.log3(self.correction.rotation))))


def capsule_residuals(
    points: NDArray[np.float64], a: NDArray, b: NDArray, r: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Signed distance e_k of each point (N, 3) to the nearest capsule (M of them) and the
    outward normal n_k (N, 3) there."""
    ab = b - a  # (M, 3)
    L2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    ap = points[:, None, :] - a[None]  # (N, M, 3)
    s = np.clip(np.einsum("nmj,mj->nm", ap, ab) / L2, 0.0, 1.0)
    diff = ap - s[..., None] * ab[None]
    norm = np.linalg.norm(diff, axis=2)
    e = norm - r[None]
    best = np.argmin(e, axis=1)
    idx = np.arange(len(points))
    n = diff[idx, best] / np.maximum(norm[idx, best], 1e-12)[:, None]
    return e[idx, best], n


def calibrate_camera(
    robot: Robot,
    q: ArrayLike,
    depth: ArrayLike,
    camera: DepthCamera,
    *,
    depth_scale: float | None = None,
    start_threshold: float = 0.3,
    final_threshold: float = 0.02,
    iterations: int = 40,
    max_points: int = 20_000,
    min_inliers: int = 200,
) -> CalibrationResult:
    """Find T_base_camera from one depth frame of the robot at configuration ``q``.

    Args:
        robot: The robot (its collision capsules and spheres are the model).
        q: θ when the frame was captured, shape (n,) [rad].
        depth: The frame (H, W): ``uint16`` scaled or float metres.
        camera: The camera with its intrinsics and the rough initial pose T_0.
        depth_scale: Units per metre of integer frames (default 1000).
        start_threshold: Inlier threshold τ of the first iteration [m] (about the initial
            pose's error at the robot's distance).
        final_threshold: τ of the last iterations [m].
        iterations: Gauss–Newton steps at most.
        max_points: Points used at most (evenly subsampled, deterministic).
        min_inliers: Fewer inliers than this is an error.

    Raises:
        CalibrationError: too few points near the robot (wrong frame, q or initial pose).
    """
    positive(start_threshold, "start_threshold")
    positive(final_threshold, "final_threshold")
    state = RobotState(robot, q)
    caps = state.capsules()
    if not caps:
        raise CalibrationError(f"robot {robot.name!r} has no capsule or sphere to align to")
    a = np.array([c.a for c in caps])
    b = np.array([c.b for c in caps])
    r = np.array([c.radius for c in caps])
    local = camera.with_pose(pin.SE3.Identity()).back_project(depth, depth_scale).points
    n_points = len(local)
    if n_points > max_points:
        local = local[:: int(np.ceil(n_points / max_points))]
    R = camera.pose.rotation.copy()
    t = camera.pose.translation.copy()
    taus = np.geomspace(start_threshold, final_threshold, max(2, iterations // 2))
    converged = False
    k = 0
    e = np.zeros(0)
    inl = np.zeros(0, dtype=bool)
    for k in range(1, iterations + 1):
        tau = float(taus[min(k - 1, len(taus) - 1)])
        p = local @ R.T + t
        e, n = capsule_residuals(p, a, b, r)
        inl = np.abs(e) < tau
        if int(inl.sum()) < min_inliers:
            raise CalibrationError(
                f"only {int(inl.sum())} of {len(p)} points lie within {tau:.3f} m of the robot's "
                f"capsules (need {min_inliers}); check q, the frame and the initial pose"
            )
        pi, ni, ei = p[inl], n[inl], e[inl]
        w = (1.0 - (ei / tau) ** 2) ** 2
        c = pi.mean(axis=0)
        J = np.hstack([ni, np.cross(pi - c, ni)])
        H = (J * w[:, None]).T @ J
        g = (J * w[:, None]).T @ ei
        H += 1e-9 * np.trace(H) * np.eye(6)
        delta = -np.linalg.solve(H, g)
        dR = pin.exp3(delta[3:])
        R = dR @ R
        t = dR @ (t - c) + c + delta[:3]
        if (tau <= final_threshold * (1 + 1e-9) and np.linalg.norm(delta[:3]) < 1e-6
                and np.linalg.norm(delta[3:]) < 1e-6):  # fmt: skip
            converged = True
            break
    p = local @ R.T + t
    e, _ = capsule_residuals(p, a, b, r)
    inl = np.abs(e) < final_threshold
    pose = pin.SE3(R, t)
    rms = float(np.sqrt(np.mean(e[inl] ** 2))) if inl.any() else float("nan")
    return CalibrationResult(pose, rms, int(inl.sum()), n_points, k,
                             camera.pose.actInv(pose), converged)  # fmt: skip
