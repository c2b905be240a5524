"""MeshCat live view, recordings and headless-browser screenshots (``hrica.viz``)."""

from .background import FrameCounts
from .browser import BrowserNotFoundError, find_chromium, meshcat_scene_ready_js, screenshot
from .cloud_layers import CLOUD_LAYERS, PointFate, cloud_labels, split_cloud
from .cloud_layers import __getattr__ as __getattr__  # ROBOT, ... of hrica ≤ 0.1: −PointFate
from .colours import cluster_colours, distance_colour
from .experiment_view import ExperimentView, link_repulsion_arrays
from .human_meshes import HumanMeshes
from .live_view import LAYERS, LiveView
from .notebook import iframe_html, notebook_view
from .overhead import measure_viewer_overhead
from .recorder import Recorder, RecordingInfo
from .server import MeshcatServer, ViewerError
from .shadow import shadow_mesh
from .shapes import TriangleMesh, arrow_mesh, capsule_mesh, frustum_segments, sphere_mesh

__all__ = [
    "CLOUD_LAYERS",
    "LAYERS",
    "BrowserNotFoundError",
    "ExperimentView",
    "FrameCounts",
    "HumanMeshes",
    "LiveView",
    "MeshcatServer",
    "PointFate",
    "Recorder",
    "RecordingInfo",
    "TriangleMesh",
    "ViewerError",
    "arrow_mesh",
    "capsule_mesh",
    "cloud_labels",
    "cluster_colours",
    "distance_colour",
    "find_chromium",
    "frustum_segments",
    "iframe_html",
    "link_repulsion_arrays",
    "measure_viewer_overhead",
    "meshcat_scene_ready_js",
    "notebook_view",
    "screenshot",
    "shadow_mesh",
    "sphere_mesh",
    "split_cloud",
]
