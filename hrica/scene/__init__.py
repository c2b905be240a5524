"""A synthetic workplace seen by a synthetic Kinect: primitives, articulated people, motions."""

from .human import (
    HUMAN_SEGMENTS,
    PELVIS_HEIGHT,
    HumanModel,
    HumanPose,
    HumanSegment,
    human_model,
    standing_placement,
)
from .kinect import KinectNoise, SyntheticFrame, SyntheticKinect
from .labels import ENVIRONMENT, HUMAN, LABEL_NAMES, NONE, ROBOT, PixelLabel
from .motions import (
    HumanMotion,
    Keyframe,
    KeyframedWalk,
    ReachArm,
    SegmentVelocities,
    WalkToward,
)
from .primitives import Box, Plane, Primitive, SceneCapsule
from .raycast import RayCast, pixel_window, raycast
from .scene import Scene, paper_environment
from .walk_and_reach import WalkAndReach

__all__ = [
    "ENVIRONMENT",
    "HUMAN",
    "HUMAN_SEGMENTS",
    "LABEL_NAMES",
    "NONE",
    "PELVIS_HEIGHT",
    "ROBOT",
    "Box",
    "HumanModel",
    "HumanMotion",
    "HumanPose",
    "HumanSegment",
    "Keyframe",
    "KeyframedWalk",
    "KinectNoise",
    "PixelLabel",
    "Plane",
    "Primitive",
    "RayCast",
    "ReachArm",
    "Scene",
    "SceneCapsule",
    "SegmentVelocities",
    "SyntheticFrame",
    "SyntheticKinect",
    "WalkAndReach",
    "WalkToward",
    "human_model",
    "paper_environment",
    "pixel_window",
    "raycast",
    "standing_placement",
]
