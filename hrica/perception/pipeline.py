r"""The perception pipeline: depth frame + capture time + joint history → obstacles O_k.

Stages (paper §V, in this order), each timed:

1. ``back_project`` — eqs 23–24; zero / out-of-range / non-finite pixels dropped.
2. ``workspace_crop`` — points outside the robot's reach and below the floor cut dropped.
3. ``self_filter`` — the robot body removed with the elements at θ(t_capture), the
   configuration interpolated from the joint history at the frame's stamp (or the latest one
   with ``align_capture_time=False``): points with clearance c(p) ≤ margin.
4. ``influence_crop`` — points with clearance c(p) > η_lim dropped (out of reach of the
   repulsive fields, eqs 15–16).
5. ``clustering`` — Euclidean clusters of the rest (connected voxels); tiny clusters are
   dropped as noise.
6. ``octree`` — each cluster becomes an :class:`~hrica.obstacles.Obstacle` with a Coal
   ``OcTree`` (default 2 cm), its centroid and a velocity from the previous frame.

With Numba installed the per-point loops of stages 1–3, 5 and 6 run as compiled kernels
(the switch :mod:`hrica.fast` chooses them); the numpy paths compute the same
fates, clusters and octrees and remain the reference. The compiled stage 1 also makes the
workspace test in the same pass over the pixels (so its time is in ``back_project``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import NamedTuple

import coal
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .. import fast
from .._validation import as_vector, check_perception_arguments, positive
from ..exceptions import InvalidParameterError
from ..obstacles import Obstacle
from ..robots.robot import Robot
from . import _kernels
from .body_filter import BodyElements, BodyFilter
from .camera import DepthCamera
from .clustering import euclidean_clusters
from .fate import PointFate
from .joint_history import JointHistory
from .plausibility import warn_if_implausible
from .tracking import CentroidTracker
from .workspace import Workspace

__all__ = [
    "KEPT",
    "NOISE",
    "OUTSIDE_INFLUENCE",
    "OUTSIDE_WORKSPACE",
    "ROBOT_REMOVED",
    "STAGES",
    "Perception",
    "PerceptionResult",
    "octree_of",
]

#: Point fate codes of :attr:`PerceptionResult.fate`: the members of :class:`PointFate`.
KEPT, ROBOT_REMOVED, OUTSIDE_WORKSPACE, OUTSIDE_INFLUENCE, NOISE = PointFate  # 0, 1, 2, 3, 4

#: Timed stages, in order.
STAGES = ("back_project", "workspace_crop", "self_filter", "influence_crop", "clustering", "octree")


#: Largest dense occupancy grid [cells] the compiled cell deduplication allocates.
_DENSE_OCTREE_CELLS = 4_000_000


def octree_of(points: NDArray[np.float64], resolution: float) -> coal.OcTree:
    """``coal.makeOctree(points, resolution)``, built from one point per occupied cell.

    Coal's octree cells are the grid cells [k·res, (k+1)·res) per axis, so the centres of the
    occupied cells give the same octree as all the points (``toBoxes()`` identical) with
    fewer insertions.
    """
    inv = 1.0 / resolution
    pts = np.ascontiguousarray(points, dtype=np.float64)
    ok = False
    if fast.enabled() and len(pts):
        u, lo_a, span_a, ok = _kernels.cell_keys(pts, inv, _DENSE_OCTREE_CELLS)
        lo, span = [int(x) for x in lo_a], [int(x) for x in span_a]
    if not ok:
        cols = [np.floor(pts[:, k] * inv).astype(np.int64) for k in range(3)]
        lo = [int(c.min()) for c in cols]
        span = [int(c.max()) - m + 1 for c, m in zip(cols, lo, strict=True)]
        key = ((cols[0] - lo[0]) * span[1] + (cols[1] - lo[1])) * span[2] + (cols[2] - lo[2])
        u = np.unique(key)
    rest, k2 = np.divmod(u, span[2])
    k0, k1 = np.divmod(rest, span[1])
    centres = np.empty((len(u), 3))
    for j, kj in enumerate((k0, k1, k2)):
        centres[:, j] = (kj + lo[j] + 0.5) * resolution
    return coal.makeOctree(centres, resolution)


class PerceptionResult(NamedTuple):
    """What one frame gave, with every intermediate cloud for the viewer.

    Attributes:
        obstacles: The obstacles O_k (one octree per cluster), largest first.
        points: All back-projected points, shape (N, 3) [m], base frame.
        pixels: Flat pixel index of each point, shape (N,).
        fate: What became of each point, shape (N,): a :class:`PointFate` value (KEPT,
            ROBOT_REMOVED, OUTSIDE_WORKSPACE, OUTSIDE_INFLUENCE or NOISE).
        cluster: Cluster (obstacle) index of each kept point, −1 otherwise, shape (N,).
        q: The configuration θ(t_capture) the self-filter used, shape (n,) [rad].
        elements: The body elements at that configuration (step 6 offsets included).
        stamp: Capture time [s].
        timings_ms: Time of each stage of :data:`STAGES` and ``"total"`` [ms].
        n_invalid: Pixels dropped as NaN / inf / negative.
        n_no_measurement: Zero pixels.
        n_out_of_range: Pixels outside the depth range.
    """

    obstacles: list[Obstacle]
    points: NDArray[np.float64]
    pixels: NDArray[np.int64]
    fate: NDArray[np.int8]
    cluster: NDArray[np.int64]
    q: NDArray[np.float64]
    elements: BodyElements
    stamp: float
    timings_ms: dict[str, float]
    n_invalid: int
    n_no_measurement: int
    n_out_of_range: int

    @property
    def kept(self) -> NDArray[np.bool_]:
        """Mask of the points that made it into obstacles, shape (N,)."""
        return self.fate == KEPT

    @property
    def robot_removed(self) -> NDArray[np.bool_]:
        """Mask of the points removed as the robot's own body, shape (N,)."""
        return self.fate == ROBOT_REMOVED

    @property
    def outside_workspace(self) -> NDArray[np.bool_]:
        """Mask of the points outside the workspace (or under the floor cut), shape (N,)."""
        return self.fate == OUTSIDE_WORKSPACE

    @property
    def outside_influence(self) -> NDArray[np.bool_]:
        """Mask of the points farther than η_lim from the robot, shape (N,)."""
        return self.fate == OUTSIDE_INFLUENCE


@dataclass
class Perception:
    """The perception pipeline of one robot and one depth camera.

    Attributes:
        robot: The robot whose body is filtered out.
        camera: The depth camera (intrinsics, pose T_rd, range).
        method: Body filter, one of :data:`~hrica.perception.body_filter.FILTER_METHODS`.
        margin: Padding of the body elements [m].
        lam: λ for the sphere method.
        eta_lim: Range of influence η_lim [m] (the paper uses 0.6 m).
        workspace: Workspace crop (default :meth:`Workspace.of_robot`).
        cluster_cell: Voxel side of the Euclidean clustering [m].
        min_cluster_points: Smaller clusters are noise.
        octree_resolution: Octree cell size [m].
        align_capture_time: Use θ at the frame's stamp (True) or the latest θ (False).
        depth_scale: Units per metre of integer frames (default 1000).
        tile: Side [px] of the image tiles the filters decide at once when they can (see
            :meth:`BodyFilter.classify`; same result, less work); default 4 px per 320
            columns; 0 evaluates every point.
        tracker: Velocity estimation from frame to frame.
    """

    robot: Robot
    camera: DepthCamera
    method: str = "spheres"
    margin: float = 0.03
    lam: int = 4
    eta_lim: float = 0.6
    workspace: Workspace | None = None
    cluster_cell: float = 0.05
    min_cluster_points: int = 30
    octree_resolution: float = 0.02
    align_capture_time: bool = True
    depth_scale: float | None = None
    tile: int | None = None
    tracker: CentroidTracker = field(default_factory=CentroidTracker)

    def __post_init__(self) -> None:
        check_perception_arguments(self.robot, self.camera)
        self.eta_lim = positive(self.eta_lim, "eta_lim")
        self.octree_resolution = positive(self.octree_resolution, "octree_resolution")
        self.body = BodyFilter(self.robot, self.method, self.margin, self.lam)
        if self.eta_lim < self.body.margin:
            raise InvalidParameterError(
                f"eta_lim ({self.eta_lim}) must be ≥ the filter margin ({self.body.margin})"
            )
        if self.tile is None:
            self.tile = max(1, round(4 * self.camera.width / 320))
        if int(self.tile) != self.tile or self.tile < 0:
            raise InvalidParameterError(f"tile must be an integer ≥ 0, got {self.tile!r}")
        self.tile = int(self.tile)
        if self.workspace is None:
            self.workspace = Workspace.of_robot(self.robot)
        # validate clustering parameters now rather than at the first frame
        euclidean_clusters(np.zeros((0, 3)), self.cluster_cell, self.min_cluster_points)

    def configuration_at(self, stamp: float, joints: JointHistory | ArrayLike) -> NDArray:
        """θ the self-filter uses for a frame captured at ``stamp``."""
        if isinstance(joints, JointHistory):
            return joints.at(stamp) if self.align_capture_time else joints.latest()
        return as_vector(joints, self.robot.nq, "q")

    def process(
        self, depth: ArrayLike, stamp: float, joints: JointHistory | ArrayLike
    ) -> PerceptionResult:
        """Run every stage on one frame.

        Args:
            depth: Depth frame (H, W): ``uint16`` scaled or float metres.
            stamp: Capture time of the frame [s].
            joints: The joint history (θ is interpolated at ``stamp``), or θ itself (n,).

        Raises:
            DepthFrameError: wrong frame shape or dtype.
            ConfigurationError: empty history or a θ of the wrong size.
        """
        timings: dict[str, float] = {}
        t_start = t0 = time.perf_counter()

        def lap(name: str) -> None:
            nonlocal t0
            t1 = time.perf_counter()
            timings[name] = (t1 - t0) * 1e3
            t0 = t1

        self.plausibility = warn_if_implausible(depth, stamp, self.camera, self.depth_scale)
        q = self.configuration_at(stamp, joints)
        ws = self.workspace
        assert ws is not None
        if fast.enabled():
            # one pass: back-projection and the workspace test (the crop lap is the rest)
            bp, inside, p_in = self.camera.back_project_in_ball(
                depth, ws.centre, ws.radius, ws.floor_z, self.depth_scale
            )
            pts = bp.points
            lap("back_project")
        else:
            bp = self.camera.back_project(depth, self.depth_scale)
            pts = bp.points
            lap("back_project")
            inside = ws.indices(pts)
            p_in = np.take(pts, inside, axis=0)
        fate = np.full(len(pts), OUTSIDE_WORKSPACE, dtype=np.int8)
        lap("workspace_crop")

        groups = None
        if self.tile > 0 and not self.body.compiled:  # the compiled filter needs no tiles
            pix = bp.pixels[inside]
            v, u = np.divmod(pix, self.camera.width)
            groups = (v // self.tile) * (self.camera.width // self.tile + 1) + u // self.tile
        robot, near = self.body.classify(p_in, q, self.eta_lim, groups)
        fate[inside[robot]] = ROBOT_REMOVED
        lap("self_filter")

        fate[inside[~robot & ~near]] = OUTSIDE_INFLUENCE
        idx = inside[near]
        lap("influence_crop")

        cl = euclidean_clusters(
            np.take(pts, idx, axis=0), self.cluster_cell, self.min_cluster_points
        )
        cluster = np.full(len(pts), -1, dtype=np.int64)
        cluster[idx] = cl.labels
        fate[idx] = np.where(cl.labels >= 0, KEPT, NOISE)
        members = [idx[cl.labels == k] for k in range(cl.count)]
        lap("clustering")

        obstacles = []
        clouds = [np.take(pts, m, axis=0) for m in members]
        centroids = np.array([[c[:, j].mean() for j in range(3)] for c in clouds]).reshape(-1, 3)
        velocities, ids = self.tracker.update(centroids, stamp)
        for k in range(len(members)):
            obstacles.append(
                Obstacle(
                    octree_of(clouds[k], self.octree_resolution),
                    pin.SE3.Identity(),
                    centroids[k].copy(),
                    velocities[k].copy(),
                    clouds[k],
                    self.octree_resolution,
                    f"cluster {ids[k]}",
                    float(stamp),
                )
            )
        lap("octree")
        timings["total"] = (time.perf_counter() - t_start) * 1e3
        return PerceptionResult(
            obstacles, pts, bp.pixels, fate, cluster, q, self.body.elements(q), float(stamp),
            timings, bp.n_invalid, bp.n_no_measurement, bp.n_out_of_range,
        )  # fmt: skip
