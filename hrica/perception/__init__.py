"""Perception (paper §V): depth camera, point-cloud filtering, obstacles."""

from ._kernels import HAVE_NUMBA, compiled_kernels
from .accuracy import perceived_distance_error
from .background import Background
from .body_filter import FILTER_METHODS, BodyElements, BodyFilter
from .camera import BackProjection, DepthCamera, Projection, look_at
from .clustering import Clusters, euclidean_clusters
from .coverage import (
    UNSEEN_OPTIONS,
    Coverage,
    UnseenCoverage,
    UnseenSpace,
    UnseenSpaceWarning,
    seen_by,
)
from .depth_io import (
    KINECT_DEPTH_SCALE,
    TUM_DEPTH_SCALE,
    DepthFrame,
    DepthSequence,
    load_depth,
    save_depth,
)
from .fate import PointFate
from .fusion import seen_free
from .joint_history import JointHistory
from .pipeline import (
    KEPT,
    NOISE,
    OUTSIDE_INFLUENCE,
    OUTSIDE_WORKSPACE,
    ROBOT_REMOVED,
    SHADOW_STAGE,
    STAGES,
    Perception,
    PerceptionResult,
)
from .shadow import boundary_cells, cell_centres, shadow_cells
from .spheres import LinkSpheres, link_spheres
from .tracking import CentroidTracker
from .workspace import Workspace

__all__ = [
    "FILTER_METHODS",
    "HAVE_NUMBA",
    "KEPT",
    "KINECT_DEPTH_SCALE",
    "NOISE",
    "OUTSIDE_INFLUENCE",
    "OUTSIDE_WORKSPACE",
    "ROBOT_REMOVED",
    "SHADOW_STAGE",
    "STAGES",
    "TUM_DEPTH_SCALE",
    "UNSEEN_OPTIONS",
    "BackProjection",
    "Background",
    "BodyElements",
    "BodyFilter",
    "CentroidTracker",
    "Clusters",
    "Coverage",
    "DepthCamera",
    "DepthFrame",
    "DepthSequence",
    "JointHistory",
    "LinkSpheres",
    "Perception",
    "PerceptionResult",
    "PointFate",
    "Projection",
    "UnseenCoverage",
    "UnseenSpace",
    "UnseenSpaceWarning",
    "Workspace",
    "boundary_cells",
    "cell_centres",
    "compiled_kernels",
    "euclidean_clusters",
    "link_spheres",
    "load_depth",
    "look_at",
    "perceived_distance_error",
    "save_depth",
    "seen_by",
    "seen_free",
    "shadow_cells",
]
