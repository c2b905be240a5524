r"""The depth sensor as a pin-hole camera (paper §V-A, eqs 23–24).

The camera frame F_d has its z axis along the optical axis (forward), x to the right of the
image and y down (the OpenCV / ROS optical-frame convention). A pixel (x_p, y_p) with depth
z_p (the z coordinate in F_d, not the range along the ray) is back-projected by eq 23,

    x_d = (x_p − x_d0) z_p / (f_d α_x),   y_d = (y_p − y_d0) z_p / (f_d α_y),   z_d = z_p,

and expressed in the robot base frame F_r ≡ F_0 by eq 24, p_r = R_rd p_d + p_rd, where
T_rd = (R_rd, p_rd) is the camera pose in the base frame. Pixel centres are at integer
coordinates: column u = x_p ∈ [0, width), row v = y_p ∈ [0, height).

The Kinect v1 depth intrinsics come from Nicolas Burrus' widely used calibration of the
Kinect v1 depth camera at 640×480 (f_d α_x = 594.21, f_d α_y = 591.04, x_d0 = 339.31,
y_d0 = 242.74 px; the same numbers ship in many Kinect v1 code bases, e.g. the
"Kinect v1 hardware" ``CameraParams`` of the Processing Kinect examples). The 320×240 mode
bins 2×2, so its intrinsics are those halved. The depth ranges are the paper's (§VI: default
[0.8, 4.0] m) and Microsoft's near mode [0.4, 3.0] m.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from functools import cached_property
from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .. import fast
from .._validation import as_vector, positive, positive_int
from ..exceptions import DepthFrameError, InvalidParameterError
from . import _kernels

__all__ = [
    "KINECT_V1_DEPTH_INTRINSICS_640",
    "PAPER_CAMERA_EYE",
    "PAPER_CAMERA_TARGET",
    "BackProjection",
    "DepthCamera",
    "Projection",
    "look_at",
]

#: Kinect v1 depth camera at 640×480: (fx, fy, cx, cy) [px] (N. Burrus' calibration).
KINECT_V1_DEPTH_INTRINSICS_640 = (
    594.21434211923247,
    591.04053696870778,
    339.30780975300314,
    242.73913761751615,
)

#: The paper's Kinect placement (§VI): 2.25 m in front of the robot, 0.96 m high [m].
PAPER_CAMERA_EYE = (2.25, 0.0, 0.96)
#: Where that camera looks: at the robot, horizontally (the optical axis along −x) [m].
PAPER_CAMERA_TARGET = (0.0, 0.0, 0.96)

_KINECT_RESOLUTIONS = {"640x480": (640, 480, 1.0), "320x240": (320, 240, 0.5)}

#: Depth of a ``uint16`` frame per metre when none is given (Kinect / OpenNI millimetres).
DEFAULT_UINT16_SCALE = 1000.0


def look_at(eye: ArrayLike, target: ArrayLike, up: ArrayLike = (0.0, 0.0, 1.0)) -> pin.SE3:
    """Camera pose T_rd at ``eye`` with its optical axis (z) through ``target``.

    The image x axis is z × up (to the right), y = z × x (down), so the image is upright for
    ``up`` (default: the base frame's z, up).

    Raises:
        InvalidParameterError: ``eye == target``, or the view direction is parallel to ``up``.
    """
    e = as_vector(eye, 3, "eye", InvalidParameterError)
    t = as_vector(target, 3, "target", InvalidParameterError)
    u = as_vector(up, 3, "up", InvalidParameterError)
    z = t - e
    nz = np.linalg.norm(z)
    if nz < 1e-9:
        raise InvalidParameterError(f"eye and target coincide at {e.tolist()}")
    z /= nz
    x = np.cross(z, u)
    nx = np.linalg.norm(x)
    if nx < 1e-9:
        raise InvalidParameterError(
            f"view direction {z.tolist()} is parallel to up {u.tolist()}; give another up"
        )
    x /= nx
    y = np.cross(z, x)
    return pin.SE3(np.column_stack([x, y, z]), e)


class BackProjection(NamedTuple):
    """Valid pixels of a depth frame as points in the base frame (eqs 23–24).

    Attributes:
        points: Points p_r, shape (N, 3) [m], base frame.
        pixels: Flat pixel index ``v · width + u`` of each point, shape (N,).
        n_invalid: Pixels dropped for NaN, inf or a negative depth.
        n_no_measurement: Pixels dropped for a zero depth (the sensor's "no measurement").
        n_out_of_range: Pixels dropped for a depth outside ``[near, far]``.
    """

    points: NDArray[np.float64]
    pixels: NDArray[np.int64]
    n_invalid: int
    n_no_measurement: int
    n_out_of_range: int


class Projection(NamedTuple):
    """Points projected into the image (the inverse of eqs 23–24).

    Attributes:
        pixels: Image coordinates (x_p, y_p) = (column, row), shape (N, 2) [px], not rounded.
        depth: Depth z_d of each point in the camera frame, shape (N,) [m]; ≤ 0 behind it.
    """

    pixels: NDArray[np.float64]
    depth: NDArray[np.float64]


@dataclass(frozen=True)
class DepthCamera:
    """A pin-hole depth camera with its pose in the robot base frame.

    Attributes:
        width: Image width [px].
        height: Image height [px].
        fx: f_d α_x [px].
        fy: f_d α_y [px].
        cx: x_d0, principal point column [px].
        cy: y_d0, principal point row [px].
        pose: T_rd, the camera (optical) frame in the base frame.
        near: Smallest measured depth [m]; nearer pixels read 0 ("no measurement").
        far: Largest measured depth [m].
        rate: Frame rate [Hz].
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    pose: pin.SE3
    near: float = 0.8
    far: float = 4.0
    rate: float = 30.0

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            object.__setattr__(self, name, positive_int(getattr(self, name), name))
        for name in ("fx", "fy", "rate"):
            object.__setattr__(self, name, positive(getattr(self, name), name))
        for name in ("cx", "cy"):
            v = float(getattr(self, name))
            if not np.isfinite(v):
                raise InvalidParameterError(f"{name} must be finite, got {v!r}")
            object.__setattr__(self, name, v)
        near = positive(self.near, "near")
        far = positive(self.far, "far")
        if far <= near:
            raise InvalidParameterError(f"depth range must have near < far, got [{near}, {far}]")
        object.__setattr__(self, "near", near)
        object.__setattr__(self, "far", far)
        if not isinstance(self.pose, pin.SE3):
            raise InvalidParameterError(f"pose must be a pin.SE3, got {type(self.pose).__name__}")
        R = self.pose.rotation
        if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
            raise InvalidParameterError("pose rotation is not a rotation matrix")
        object.__setattr__(self, "pose", pin.SE3(self.pose))

    # ------------------------------------------------------------------ presets
    @classmethod
    def kinect_v1(
        cls,
        resolution: str = "320x240",
        *,
        near_mode: bool = False,
        pose: pin.SE3 | None = None,
    ) -> DepthCamera:
        """The Kinect v1 depth camera of the paper (30 Hz).

        Args:
            resolution: ``"320x240"`` (the paper's) or ``"640x480"``.
            near_mode: Range [0.4, 3.0] m instead of the default [0.8, 4.0] m.
            pose: T_rd; default the paper's placement :meth:`paper_pose`.
        """
        if resolution not in _KINECT_RESOLUTIONS:
            raise InvalidParameterError(
                f"unknown Kinect v1 resolution {resolution!r}; valid: "
                f"{', '.join(_KINECT_RESOLUTIONS)}"
            )
        w, h, s = _KINECT_RESOLUTIONS[resolution]
        fx, fy, cx, cy = KINECT_V1_DEPTH_INTRINSICS_640
        near, far = (0.4, 3.0) if near_mode else (0.8, 4.0)
        return cls(
            w, h, fx * s, fy * s, cx * s, cy * s,
            cls.paper_pose() if pose is None else pose, near, far, 30.0,
        )  # fmt: skip

    @staticmethod
    def paper_pose() -> pin.SE3:
        """T_rd of the paper's setup: at (2.25, 0, 0.96) m, looking at the robot along −x."""
        return look_at(PAPER_CAMERA_EYE, PAPER_CAMERA_TARGET)

    def with_pose(self, pose: pin.SE3) -> DepthCamera:
        """The same camera at another pose T_rd."""
        return replace(self, pose=pin.SE3(pose))

    def aimed(self, eye: ArrayLike, target: ArrayLike) -> DepthCamera:
        """The same camera at ``eye`` looking at ``target`` (see :func:`look_at`)."""
        return self.with_pose(look_at(eye, target))

    # --------------------------------------------------------------- properties
    @property
    def shape(self) -> tuple[int, int]:
        """Image shape ``(height, width)``."""
        return (self.height, self.width)

    @property
    def intrinsics(self) -> NDArray[np.float64]:
        """The projection matrix T_p, shape (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @cached_property
    def rays(self) -> NDArray[np.float64]:
        """Per-pixel ray (x_d/z_d, y_d/z_d, 1) in the camera frame, shape (H·W, 3), read-only.

        The point at depth z_p of pixel k is ``z_p · rays[k]`` (eq 23 with z_p factored out).
        """
        u = (np.arange(self.width, dtype=np.float64) - self.cx) / self.fx
        v = (np.arange(self.height, dtype=np.float64) - self.cy) / self.fy
        r = np.empty((self.height, self.width, 3))
        r[..., 0] = u[None, :]
        r[..., 1] = v[:, None]
        r[..., 2] = 1.0
        r = r.reshape(-1, 3)
        r.setflags(write=False)
        return r

    @cached_property
    def ray_norms2(self) -> NDArray[np.float64]:
        """‖ray‖² per pixel, shape (H·W,), read-only (the same in every frame)."""
        r = np.einsum("ij,ij->i", self.rays, self.rays)
        r.setflags(write=False)
        return r

    @cached_property
    def rays_base(self) -> NDArray[np.float64]:
        """The rays rotated into the base frame, R_rd · rays, shape (H·W, 3), read-only."""
        r = self.rays @ self.pose.rotation.T
        r.setflags(write=False)
        return r

    @cached_property
    def _rays_base_t(self) -> NDArray[np.float64]:
        """``rays_base`` transposed to (3, H·W), contiguous per coordinate."""
        return np.ascontiguousarray(self.rays_base.T)

    # ------------------------------------------------------------ eqs 23-24
    def depth_in_metres(
        self, depth: ArrayLike, depth_scale: float | None = None
    ) -> NDArray[np.float64]:
        """A depth frame as float metres, shape (H, W); checks shape and dtype.

        ``uint16`` (and other integer) frames are divided by ``depth_scale`` (default
        1000 per metre, Kinect/OpenNI millimetres); float frames are metres unless
        ``depth_scale`` is given.

        Raises:
            DepthFrameError: wrong shape, a non-numeric dtype or a depth scale ≤ 0.
        """
        d = np.asarray(depth)
        if d.shape != self.shape:
            raise DepthFrameError(
                f"depth frame has shape {d.shape}; this camera is {self.width}×{self.height}, "
                f"so the frame must have shape {self.shape} (rows, columns)"
            )
        if d.dtype == np.bool_ or not (
            np.issubdtype(d.dtype, np.integer) or np.issubdtype(d.dtype, np.floating)
        ):
            raise DepthFrameError(
                f"depth dtype {d.dtype} is not supported; give uint16 (scaled) or float metres"
            )
        if np.issubdtype(d.dtype, np.integer):
            scale = DEFAULT_UINT16_SCALE if depth_scale is None else depth_scale
        else:
            scale = 1.0 if depth_scale is None else depth_scale
        try:
            scale = positive(scale, "depth_scale")
        except InvalidParameterError as exc:
            raise DepthFrameError(str(exc)) from exc
        if scale == 1.0:
            return np.ascontiguousarray(d, dtype=np.float64)  # no copy for float64 metres
        return d.astype(np.float64) / scale

    def back_project(self, depth: ArrayLike, depth_scale: float | None = None) -> BackProjection:
        """Back-project a depth frame to base-frame points (eqs 23–24), vectorised.

        Zero pixels are "no measurement", pixels outside ``[near, far]`` are out of range,
        NaN/inf/negative pixels are invalid: all three are dropped and counted, never
        propagated. An all-zero frame gives an empty cloud (shape (0, 3)).

        Args:
            depth: Frame of shape (H, W): ``uint16`` scaled by ``depth_scale`` (default
                1000 per metre) or float metres.
            depth_scale: Depth units per metre (1000 Kinect/OpenNI, 5000 TUM RGB-D).

        Raises:
            DepthFrameError: wrong shape or dtype (see :meth:`depth_in_metres`).
        """
        if fast.enabled():  # the compiled pass with a crop that keeps every point
            return self.back_project_in_ball(depth, np.zeros(3), np.inf, -np.inf, depth_scale)[0]
        z = self.depth_in_metres(depth, depth_scale).reshape(-1)
        keep = z >= self.near  # NaN compares False
        keep &= z <= self.far
        n_zero = int(np.count_nonzero(z == 0))
        n_kept = int(np.count_nonzero(keep))
        n_invalid = 0
        if n_kept + n_zero < z.size:  # count the rest: invalid or out of range
            with np.errstate(invalid="ignore"):
                n_invalid = int(np.count_nonzero(~np.isfinite(z) | (z < 0)))
        n_out = int(z.size - n_invalid - n_zero - n_kept)
        idx = np.flatnonzero(keep)
        zk = z[idx]
        # p_r = R_rd (z_p · ray) + p_rd, with ray = ((x_p − x_d0)/f α_x, (y_p − y_d0)/f α_y, 1);
        # one coordinate at a time (1-D gathers are several times faster than (N, 3) ones)
        pts = np.empty((len(idx), 3))
        rays_t = self._rays_base_t
        for k in range(3):
            np.multiply(np.take(rays_t[k], idx), zk, out=pts[:, k])
            pts[:, k] += self.pose.translation[k]
        return BackProjection(pts, idx.astype(np.int64), n_invalid, n_zero, n_out)

    def back_project_in_ball(
        self,
        depth: ArrayLike,
        centre: ArrayLike,
        radius: float,
        floor_z: float = -np.inf,
        depth_scale: float | None = None,
    ) -> tuple[BackProjection, NDArray[np.int64], NDArray[np.float64]]:
        """:meth:`back_project`, and which points lie in a ball above a floor cut.

        The points with ‖p − centre‖² ≤ radius² and z ≥ ``floor_z`` (the workspace crop of
        :class:`~hrica.perception.Workspace`) are found in the same pass over the pixels when
        the compiled kernels are on.

        Returns:
            ``(back_projection, inside, inside_points)``: the full back-projection, the
            indices of the points in the ball (K,), and those points (K, 3) [m].

        Raises:
            DepthFrameError: wrong shape or dtype (see :meth:`depth_in_metres`).
        """
        c = np.asarray(centre, dtype=np.float64).reshape(3)
        r2 = float(radius) ** 2
        if fast.enabled():
            z = self.depth_in_metres(depth, depth_scale).reshape(-1)
            pts, idx, inside, p_in, n_invalid, n_zero = _kernels.back_project_crop(
                z, self._rays_base_t, self.pose.translation, self.near, self.far, c, r2,
                float(floor_z),
            )  # fmt: skip
            n_out = int(z.size - n_invalid - n_zero - len(idx))
            return BackProjection(pts, idx, int(n_invalid), int(n_zero), n_out), inside, p_in
        bp = self.back_project(depth, depth_scale)
        p = bp.points
        d2 = (p[:, 0] - c[0]) ** 2
        d2 += (p[:, 1] - c[1]) ** 2
        d2 += (p[:, 2] - c[2]) ** 2
        inside = np.flatnonzero((d2 <= r2) & (p[:, 2] >= floor_z))
        return bp, inside, np.take(p, inside, axis=0)

    def project(self, points: ArrayLike) -> Projection:
        """Project base-frame points into the image: the inverse of eqs 23–24.

        p_d = R_rdᵀ (p_r − p_rd), then x_p = f_d α_x x_d / z_d + x_d0, y_p = f_d α_y y_d / z_d
        + y_d0. Points with z_d ≤ 0 get NaN pixel coordinates (they are behind the camera).

        Raises:
            InvalidParameterError: ``points`` is not an (N, 3) finite array.
        """
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim == 1 and pts.shape == (3,):
            pts = pts[None, :]
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise InvalidParameterError(f"points must have shape (N, 3), got {pts.shape}")
        if not np.all(np.isfinite(pts)):
            raise InvalidParameterError("points contain NaN or inf")
        u, v, z = self.image_coordinates(pts)
        pix = np.full((len(pts), 2), np.nan)
        front = z > 0
        pix[front, 0] = u[front]
        pix[front, 1] = v[front]
        return Projection(pix, z.copy())

    def image_coordinates(
        self, points: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """:meth:`project` unchecked, as ``(x_p, y_p, z_d)`` (N,) of points (N, 3) [m]; x_p
        and y_p mean nothing where z_d ≤ 0 (hrica's one pin-hole projection)."""
        pd = (points - self.pose.translation) @ self.pose.rotation
        z = pd[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            return self.fx * pd[:, 0] / z + self.cx, self.fy * pd[:, 1] / z + self.cy, z
