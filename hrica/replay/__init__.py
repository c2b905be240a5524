"""Recorded sensor data: ROS bags and depth folders, shadow-mode replay, synthetic recordings."""

from .bag import BAG_FORMATS, read_bag, write_bag
from .folder import read_folder, write_folder
from .recording import (
    DEPTH_ENCODINGS,
    BagError,
    CameraInfo,
    DepthImage,
    JointStates,
    Recording,
    Transform,
)
from .shadow import MAX_JOINT_GAP_S, ReplayResult, ShadowFrame, camera_of, replay
from .synthetic import record_sim
from .tf import lookup

__all__ = [
    "BAG_FORMATS",
    "DEPTH_ENCODINGS",
    "MAX_JOINT_GAP_S",
    "BagError",
    "CameraInfo",
    "DepthImage",
    "JointStates",
    "Recording",
    "ReplayResult",
    "ShadowFrame",
    "Transform",
    "camera_of",
    "lookup",
    "read_bag",
    "read_folder",
    "record_sim",
    "replay",
    "write_bag",
    "write_folder",
]
