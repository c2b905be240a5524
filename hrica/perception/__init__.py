"""Perception (paper §V): depth camera, point-cloud filtering, obstacles."""

from .camera import BackProjection, DepthCamera, Projection, look_at
from .depth_io import (
    KINECT_DEPTH_SCALE,
    TUM_DEPTH_SCALE,
    DepthFrame,
    DepthSequence,
    load_depth,
    save_depth,
)
from .spheres import LinkSpheres, link_spheres

__all__ = [
    "KINECT_DEPTH_SCALE",
    "TUM_DEPTH_SCALE",
    "BackProjection",
    "DepthCamera",
    "DepthFrame",
    "DepthSequence",
    "LinkSpheres",
    "Projection",
    "link_spheres",
    "load_depth",
    "look_at",
    "save_depth",
]
