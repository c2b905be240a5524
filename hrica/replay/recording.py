"""A recorded run in memory: depth images, camera intrinsics, joint states, transforms.

What :func:`~hrica.replay.read_bag` and :func:`~hrica.replay.read_folder` return and what
:func:`~hrica.replay.write_bag` writes. Times are integer nanoseconds, as in ROS headers;
:meth:`Recording.seconds` turns them into the float seconds the pipeline uses, relative to the
recording's first stamp (float64 keeps 0.2 ns there; absolute UNIX seconds would keep 0.2 µs).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from ..exceptions import HricaError

__all__ = [
    "DEPTH_ENCODINGS",
    "BagError",
    "CameraInfo",
    "DepthImage",
    "JointStates",
    "Recording",
    "Transform",
]

#: Depth image encodings read, with their units per metre (``None``: float metres).
DEPTH_ENCODINGS: dict[str, float | None] = {
    "16UC1": 1000.0,
    "mono16": 1000.0,
    "32FC1": None,
    "64FC1": None,
}


class BagError(HricaError, ValueError):
    """A recording that cannot be replayed: a missing topic, an unknown encoding, joint names
    that do not match the model, a distorted camera, a frame of the wrong size, ..."""


@dataclass(frozen=True)
class DepthImage:
    """One depth image as recorded.

    Attributes:
        stamp_ns: Capture time (header stamp) [ns].
        depth: Pixels, shape (H, W): ``uint16`` (16UC1, mm) or ``float32`` (32FC1, m).
        encoding: ``"16UC1"``, ``"mono16"`` or ``"32FC1"``.
        frame_id: The camera frame of the header.
    """

    stamp_ns: int
    depth: NDArray
    encoding: str
    frame_id: str = ""

    @property
    def depth_scale(self) -> float | None:
        """Units per metre of the pixels (``None``: metres)."""
        return DEPTH_ENCODINGS[self.encoding]


@dataclass(frozen=True)
class CameraInfo:
    """Pin-hole intrinsics of the depth camera (``sensor_msgs/CameraInfo``).

    Attributes:
        width, height: Image size [px].
        fx, fy, cx, cy: Focal lengths and principal point [px] (from K).
        distortion_model: ``"plumb_bob"``, ``"rational_polynomial"``, ... or ``""``.
        distortion: The coefficients D.
        frame_id: The optical frame of the header.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion_model: str = "plumb_bob"
    distortion: tuple[float, ...] = ()
    frame_id: str = ""

    def check_undistorted(self) -> None:
        """Raise :class:`BagError` for a distorted camera.

        Distorted depth images are refused, not undistorted: remapping a depth image
        interpolates depth across object edges (points in mid-air). Rectify upstream
        (``image_proc`` / ``depth_image_proc``) and record the rectified topic.
        """
        if any(abs(d) > 0.0 for d in self.distortion):
            raise BagError(
                f"camera {self.frame_id!r} has {self.distortion_model} distortion "
                f"{list(self.distortion)}; hrica replays undistorted (rectified) depth only: "
                "record the rectified depth topic (image_proc / depth_image_proc)"
            )


@dataclass(frozen=True)
class JointStates:
    """Joint states by name (``sensor_msgs/JointState``), in recording order.

    Attributes:
        stamps_ns: Header stamps, shape (m,) [ns].
        names: Joint names of the messages (the same in every message).
        positions: Positions, shape (m, len(names)) [rad or m].
    """

    stamps_ns: NDArray[np.int64]
    names: tuple[str, ...]
    positions: NDArray[np.float64]


@dataclass(frozen=True)
class Transform:
    """One ``geometry_msgs/TransformStamped``: the pose of ``child`` in ``parent``.

    Attributes:
        stamp_ns: Header stamp [ns].
        parent, child: Frame ids.
        pose: T_parent_child.
        static: From ``/tf_static``.
    """

    stamp_ns: int
    parent: str
    child: str
    pose: pin.SE3
    static: bool


@dataclass
class Recording:
    """A recorded run.

    Attributes:
        frames: Depth images in recording order: a list, or a lazy sequence that reads one
            image at a time from the bag or folder (:class:`~hrica.replay.bag.BagFrames`).
        camera: Intrinsics.
        joints: Joint states.
        transforms: ``/tf_static`` and ``/tf`` transforms.
        source: Where it was read from.
    """

    frames: Sequence[DepthImage]
    camera: CameraInfo
    joints: JointStates
    transforms: list[Transform] = field(default_factory=list)
    source: str = "memory"

    @property
    def t0_ns(self) -> int:
        """Time 0 of :meth:`seconds` [ns]: the first frame's or the earliest joint state's
        stamp, whichever is earlier (the frames are not all read for it)."""
        stamps = [self.frames[0].stamp_ns] if len(self.frames) else []
        if len(self.joints.stamps_ns):
            stamps.append(int(np.min(self.joints.stamps_ns)))
        return min(stamps) if stamps else 0

    def seconds(self, stamp_ns: int | NDArray[np.int64]) -> float | NDArray[np.float64]:
        """Stamp(s) [ns] as seconds since :attr:`t0_ns`."""
        t = (np.asarray(stamp_ns, dtype=np.int64) - self.t0_ns) * 1e-9
        return float(t) if t.ndim == 0 else t
