r"""Depth-camera placements for the paper's workplace (§VI and §VI's remedy: more sensors).

The paper's Kinect stands 2.25 m in front of the robot at 0.96 m height (``"front"``, aimed
at the left arm's working area as in the experiments). A second camera with a line of sight
orthogonal to the first sees what the first cannot (the side of a person that faces away
from it):

* ``"front"`` — at (2.25, 0, 0.96) m, looking at (0.5, 0.6, 1.1) m (along ≈ −x).
* ``"side"`` — at (0.4, 2.9, 1.5) m, on the left arm's side, looking at (0.6, 0.6, 1.1) m
  (along ≈ −y), over the person walking across in front of the robot.
* ``"top"`` — at (0.8, 0.6, 3.0) m, looking straight down at (0.8, 0.6, 1.0) m, the image's
  up toward the robot (−x).

All are Kinect v1 depth cameras (:meth:`~hrica.perception.DepthCamera.kinect_v1`; 57°×43°
field of view, range [0.8, 4.0] m).
"""

from __future__ import annotations

from collections.abc import Sequence

from ..exceptions import InvalidParameterError
from ..perception.camera import PAPER_CAMERA_EYE, DepthCamera, look_at

__all__ = ["CAMERA_PRESETS", "camera_preset", "camera_presets"]

#: name → (eye, target, up) [m] of the presets.
CAMERA_PRESETS: dict[str, tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...]]] = {
    "front": (PAPER_CAMERA_EYE, (0.5, 0.6, 1.1), (0.0, 0.0, 1.0)),
    "side": ((0.4, 2.9, 1.5), (0.6, 0.6, 1.1), (0.0, 0.0, 1.0)),
    "top": ((0.8, 0.6, 3.0), (0.8, 0.6, 1.0), (-1.0, 0.0, 0.0)),
}


def camera_preset(name: str, resolution: str = "320x240") -> DepthCamera:
    """The Kinect v1 of preset ``name`` (one of :data:`CAMERA_PRESETS`).

    Raises:
        InvalidParameterError: an unknown name or resolution.
    """
    if name not in CAMERA_PRESETS:
        raise InvalidParameterError(
            f"unknown camera preset {name!r}; valid: {', '.join(CAMERA_PRESETS)}"
        )
    eye, target, up = CAMERA_PRESETS[name]
    return DepthCamera.kinect_v1(resolution, pose=look_at(eye, target, up))


def camera_presets(names: str | Sequence[str], resolution: str = "320x240") -> list[DepthCamera]:
    """Cameras of several presets: a list of names or a comma-separated string
    (``"front,side"``).

    Raises:
        InvalidParameterError: no name, an unknown or a repeated one.
    """
    items = [n.strip() for n in names.split(",")] if isinstance(names, str) else list(names)
    if not items or any(not n for n in items):
        raise InvalidParameterError(f"give camera presets like 'front,side', got {names!r}")
    if len(set(items)) != len(items):
        raise InvalidParameterError(f"camera presets repeat: {names!r}")
    return [camera_preset(n, resolution) for n in items]
