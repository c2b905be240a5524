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

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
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
from . import _shadow_kernels
from .background import Background
from .body_filter import BodyElements, BodyFilter
from .camera import BackProjection, DepthCamera
from .clustering import euclidean_clusters
from .coverage import UNSEEN_OPTIONS, UnseenSpace
from .fate import PointFate
from .fusion import seen_free
from .joint_history import JointHistory
from .plausibility import warn_if_implausible
from .shadow import _DENSE_SHADOW_CELLS as _MAX_CELLS
from .shadow import _boundary_and_first, cell_centres, shadow_cells, unique_cells
from .tracking import CentroidTracker
from .workspace import Workspace

__all__ = [
    "BACKGROUND",
    "KEPT",
    "NOISE",
    "OUTSIDE_INFLUENCE",
    "OUTSIDE_WORKSPACE",
    "ROBOT_REMOVED",
    "SHADOW_STAGE",
    "STAGES",
    "Perception",
    "PerceptionResult",
    "octree_of",
]

#: Point fate codes of :attr:`PerceptionResult.fate`: the members of :class:`PointFate`.
KEPT, ROBOT_REMOVED, OUTSIDE_WORKSPACE, OUTSIDE_INFLUENCE, NOISE, BACKGROUND = PointFate

#: Timed stages, in order.
STAGES = ("back_project", "workspace_crop", "self_filter", "influence_crop", "clustering", "octree")

#: The stage of the occlusion shadows (in the timings only when ``occlusion`` is on).
SHADOW_STAGE = "shadow"


#: Clearance band [m] of a cluster's front (:meth:`Perception._near_centroids`).
_FRONT_BAND = 0.02

#: Largest dense occupancy grid [cells] the compiled cell deduplication allocates.
_DENSE_OCTREE_CELLS = 4_000_000


def octree_of(points: NDArray[np.float64], resolution: float) -> coal.OcTree:
    """``coal.makeOctree(points, resolution)``, built from one point per occupied cell.

    Coal's octree cells are the grid cells [k·res, (k+1)·res) per axis, so the centres of the
    occupied cells give the same octree as all the points (``toBoxes()`` identical) with
    fewer insertions.
    """
    cells = np.floor(np.asarray(points, dtype=np.float64) * (1.0 / resolution)).astype(np.int64)
    ok = False
    if fast.enabled() and len(cells):  # the distinct cells in lexicographic order
        empty = np.zeros((0, 3), dtype=np.int64)
        u, ok = _shadow_kernels.boundary_kernel(cells, empty, _DENSE_OCTREE_CELLS)[2:]
    centres = cell_centres(u if ok else unique_cells(cells), resolution)
    return coal.makeOctree(centres, resolution)


def _bounds(cloud: NDArray[np.float64], res: float) -> NDArray[np.float64]:
    """The obstacle's box, the points' box grown by one cell (what
    :class:`~hrica.obstacles.Obstacle` computes), per column (numpy's ``min(axis=0)`` on an
    (N, 3) array is ≈ 20× slower here); the same values, bit for bit."""
    lo = [float(cloud[:, j].min()) for j in range(3)]
    hi = [float(cloud[:, j].max()) for j in range(3)]
    return np.array([lo, hi]) + np.array([[-res], [res]])


class PerceptionResult(NamedTuple):
    """What one frame gave, with every intermediate cloud for the viewer.

    Attributes:
        obstacles: The obstacles O_k (one octree per cluster), largest first.
        points: All back-projected points, shape (N, 3) [m], base frame.
        pixels: Flat pixel index of each point, shape (N,).
        fate: What became of each point, shape (N,): a :class:`PointFate` value (KEPT,
            ROBOT_REMOVED, OUTSIDE_WORKSPACE, OUTSIDE_INFLUENCE, NOISE or BACKGROUND).
        cluster: Cluster (obstacle) index of each kept point, −1 otherwise, shape (N,).
        q: The configuration θ(t_capture) the self-filter used, shape (n,) [rad].
        elements: The body elements at that configuration (step 6 offsets included).
        stamp: Capture time [s].
        timings_ms: Time of each stage of :data:`STAGES` and ``"total"`` [ms].
        n_invalid: Pixels dropped as NaN / inf / negative.
        n_no_measurement: Zero pixels.
        n_out_of_range: Pixels outside the depth range.
        view: Camera (index into :attr:`Perception.cameras`) of each point, shape (N,).
        shadow: Centres of the shadow cells in the obstacles (occlusion on), shape (M, 3)
            [m], for the viewer.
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
    view: NDArray[np.int64] | None = None
    shadow: NDArray[np.float64] | None = None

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
    """The perception pipeline of one robot and one or several depth cameras.

    With several cameras, :meth:`process_views` takes one frame per camera (each with its own
    capture time; the self-filter of each frame uses θ at that time) and fuses them into one
    obstacle set: the clouds of all cameras are cropped, filtered and clustered together (an
    object seen by two cameras is one cluster, one obstacle).

    Occlusion (``occlusion=True``; off by default, the paper's perception): every kept point
    also occupies its shadow, the segment of its camera ray behind it, ``shadow_depth_m`` deep
    (or to the workspace limit), as octree cells of the cluster's obstacle
    (:mod:`~hrica.perception.shadow`); the robot's own pixels cast no shadow, and shadow cells
    in the robot's padded body are dropped. Points up to η_lim + ``shadow_depth_m`` (+ two
    cell half-diagonals) from the robot are clustered, since their shadows can reach into the
    range of influence; cells count when their centre is within η_lim + ``resolution·√3/2``.
    With several cameras, a shadow cell of camera a is cleared when another camera b saw
    through it (:func:`~hrica.perception.fusion.seen_free`): every pixel ray of b through the
    cell grown by ρ = v_h·|t_a − t_b| (motion, any direction) measured a valid depth beyond
    it by more than ``clear_noise_m`` (depth noise, along b's rays), and
    |t_a − t_b| ≤ ``clear_max_age_s``. Measured points are never cleared; a pixel without a
    measurement never clears. Interior cells (all 26 neighbours occupied) are left out of the
    obstacles' octrees (:func:`~hrica.perception.shadow.boundary_cells`: no distance changes);
    :attr:`PerceptionResult.shadow` holds every shadow cell.

    One camera against several: ``shadow_depth_m`` is an assumption (nothing hidden is
    thicker); with one camera nothing checks it, with several the other cameras' free space
    bounds every shadow. The sound comparison of the space they block is therefore the one
    without the assumption, ``shadow_depth_m=math.inf``: then a cell is blocked only if it is
    hidden from every camera that has it in view, so a second camera can only clear cells
    inside the first one's view (blocked₂ ⊆ blocked₁ there, up to the clearing margins);
    outside it one camera treats what it cannot see as free, two do not. At a finite depth
    two cameras block *more* than one where the first camera's shadow is too short (the
    second one sees that the hidden space goes deeper).

    Attributes:
        robot: The robot whose body is filtered out.
        camera: The depth camera (intrinsics, pose T_rd, range), or a sequence of cameras.
        method: Body filter, one of :data:`~hrica.perception.body_filter.FILTER_METHODS`.
        margin: Padding of the body elements [m].
        lam: λ for the sphere method.
        eta_lim: Range of influence η_lim [m] (the paper uses 0.6 m).
        workspace: Workspace crop (default :meth:`Workspace.of_robot`: the reach ball padded
            by 5 cm; with ``occlusion`` padded by :attr:`candidate_limit`, since a point that
            far beyond the reach casts a shadow into η_lim of the arm and a smaller ball would
            crop it).
        cluster_cell: Voxel side of the Euclidean clustering [m].
        min_cluster_points: Smaller clusters are noise.
        octree_resolution: Octree cell size [m].
        align_capture_time: Use θ at the frame's stamp (True) or the latest θ (False).
        depth_scale: Units per metre of integer frames (default 1000).
        tile: Side [px] of the image tiles the filters decide at once when they can (see
            :meth:`BodyFilter.classify`; same result, less work); default 4 px per 320
            columns; 0 evaluates every point.
        tracker: Velocity estimation from frame to frame.
        near_radius: None (the paper's): an obstacle's velocity is its cluster centroid's.
            A radius r [m]: the velocity of the cluster's near part, its kept points within
            r of its point closest to the robot (clearance c(p) minimal), when the tracker
            follows it (:class:`~hrica.perception.CentroidTracker`, ``near``); a hand
            reaching for the arm from a standing body moves it, not the centroid.
        occlusion: Treat the shadow behind every kept point as occupied.
        shadow_depth_m: Depth of the shadows [m] (> 0; ``math.inf``: to the workspace limit).
        clear_speed: v_h, the speed of hidden objects in the clearing rule [m/s] (1.6, the
            walking speed of ISO 13855).
        clear_noise_m: Depth error allowed for in the clearing rule [m]: the clearing camera
            must measure this much beyond the cell (not a sideways growth of the cell).
        clear_max_age_s: Frames farther apart in time never clear each other's shadows [s].
        clear_pixel_margin: Pixels added on every side of the clearing rectangle (depth edges
            bleed by about a pixel; 0 for exact synthetic depth).
        background: None (the paper's), or per camera its static
            :class:`~hrica.perception.Background` (or None): readings at or behind it are
            BACKGROUND points, and its minimum-range rule fills the frame first.
        unseen: ``"free"`` (the paper's): what no camera sees is free; ``"occupied"``: the
            cells no camera sees within η_lim of the reach join every frame's obstacles
            (:attr:`unseen_space`, :mod:`~hrica.perception.coverage`).
    """

    robot: Robot
    camera: DepthCamera | Sequence[DepthCamera]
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
    near_radius: float | None = None
    occlusion: bool = False
    shadow_depth_m: float = 0.3
    clear_speed: float = 1.6
    clear_noise_m: float = 0.02
    clear_max_age_s: float = 0.1
    clear_pixel_margin: int = 1
    background: Sequence[Background | None] | None = None
    unseen: str = "free"

    def __post_init__(self) -> None:
        several = isinstance(self.camera, (list, tuple))
        cams = tuple(self.camera) if several else (self.camera,)
        if not cams:
            raise InvalidParameterError("camera: give a DepthCamera or a non-empty list of them")
        for c in cams:
            check_perception_arguments(self.robot, c)
        self.cameras: tuple[DepthCamera, ...] = cams
        if self.background is not None and len(self.background) != len(cams):
            raise InvalidParameterError(f"background: give one per camera ({len(cams)}) or None")
        self.camera = cams[0]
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
        if not isinstance(self.occlusion, (bool, np.bool_)):
            raise InvalidParameterError(f"occlusion must be True or False, got {self.occlusion!r}")
        self.occlusion = bool(self.occlusion)
        depth = float(self.shadow_depth_m)
        if not depth > 0:
            raise InvalidParameterError(
                f"shadow_depth_m must be > 0 [m] (math.inf: to the workspace limit), got "
                f"{self.shadow_depth_m!r}"
            )
        self.shadow_depth_m = depth
        if self.workspace is None:
            # the paper's crop: the reach ball padded by 5 cm; with occlusion padded by the
            # casters' limit, since a point that far from the reach casts a shadow into η_lim
            self.workspace = Workspace.of_robot(self.robot, padding=0.05)
            if self.occlusion:
                pad = max(0.05, self.candidate_limit)
                self.workspace = Workspace.of_robot(self.robot, padding=pad)
        if self.near_radius is not None:
            self.near_radius = positive(self.near_radius, "near_radius")
        self.clear_speed = positive(self.clear_speed, "clear_speed", allow_zero=True)
        self.clear_noise_m = positive(self.clear_noise_m, "clear_noise_m", allow_zero=True)
        self.clear_max_age_s = positive(self.clear_max_age_s, "clear_max_age_s", allow_zero=True)
        pad = self.clear_pixel_margin
        if isinstance(pad, bool) or int(pad) != pad or pad < 0:
            raise InvalidParameterError(f"clear_pixel_margin must be an integer ≥ 0, got {pad!r}")
        self.clear_pixel_margin = int(pad)
        if self.unseen not in UNSEEN_OPTIONS:
            raise InvalidParameterError(
                f"unseen must be one of {UNSEEN_OPTIONS}, got {self.unseen!r}"
            )
        # validate clustering parameters now rather than at the first frame
        euclidean_clusters(np.zeros((0, 3)), self.cluster_cell, self.min_cluster_points)

    @cached_property
    def unseen_space(self) -> UnseenSpace:
        """The cells no camera sees around the robot (built on first use; static)."""
        return UnseenSpace(self.robot, self.cameras, self.eta_lim)

    @property
    def half_diagonal(self) -> float:
        """Half the octree cell's diagonal, resolution·√3/2 [m]."""
        return 0.5 * math.sqrt(3.0) * self.octree_resolution

    @property
    def candidate_limit(self) -> float:
        """Clearance [m] up to which points are clustered: η_lim, or with occlusion
        η_lim + shadow depth + two cell half-diagonals (capped by the workspace diameter)."""
        if not self.occlusion:
            return self.eta_lim
        ws = self.workspace
        assert ws is not None
        reach = min(self.shadow_depth_m, 2.0 * ws.radius)
        return self.eta_lim + reach + 2.0 * self.half_diagonal

    def configuration_at(self, stamp: float, joints: JointHistory | ArrayLike) -> NDArray:
        """θ the self-filter uses for a frame captured at ``stamp``."""
        if isinstance(joints, JointHistory):
            return joints.at(stamp) if self.align_capture_time else joints.latest()
        return as_vector(joints, self.robot.nq, "q")

    def process(
        self, depth: ArrayLike, stamp: float, joints: JointHistory | ArrayLike
    ) -> PerceptionResult:
        """Run every stage on one frame (of a single-camera pipeline).

        Args:
            depth: Depth frame (H, W): ``uint16`` scaled or float metres.
            stamp: Capture time of the frame [s].
            joints: The joint history (θ is interpolated at ``stamp``), or θ itself (n,).

        Raises:
            DepthFrameError: wrong frame shape or dtype.
            ConfigurationError: empty history or a θ of the wrong size.
            InvalidParameterError: the pipeline has several cameras (use
                :meth:`process_views`).
        """
        if len(self.cameras) != 1:
            raise InvalidParameterError(
                f"this pipeline has {len(self.cameras)} cameras: give one frame per camera to "
                "process_views([(depth, stamp), ...], joints)"
            )
        return self.process_views([(depth, stamp)], joints)

    def process_views(
        self,
        frames: Sequence[tuple[ArrayLike, float]],
        joints: JointHistory | ArrayLike,
    ) -> PerceptionResult:
        """Run every stage on one frame per camera and fuse them into one obstacle set.

        Args:
            frames: ``(depth, stamp)`` per camera, in the order of :attr:`cameras`.
            joints: The joint history (θ is interpolated at each stamp), or θ itself (n,).

        Raises:
            InvalidParameterError: not one frame per camera.
            DepthFrameError: wrong frame shape or dtype.
            ConfigurationError: empty history or a θ of the wrong size.
        """
        if len(frames) != len(self.cameras):
            raise InvalidParameterError(
                f"give one (depth, stamp) per camera: {len(self.cameras)} cameras, "
                f"{len(frames)} frames"
            )
        timings: dict[str, float] = dict.fromkeys(STAGES, 0.0)
        if self.occlusion:
            timings[SHADOW_STAGE] = 0.0
        t_start = t0 = time.perf_counter()

        def lap(name: str) -> None:
            nonlocal t0
            t1 = time.perf_counter()
            timings[name] += (t1 - t0) * 1e3
            t0 = t1

        views = [
            self._view(k, depth, stamp, joints, lap) for k, (depth, stamp) in enumerate(frames)
        ]
        self.plausibility = views[0].plausibility
        if len(views) == 1:
            v0 = views[0]
            pts, pixels, fate, idx = v0.bp.points, v0.bp.pixels, v0.fate, v0.near
            view = np.zeros(len(pts), dtype=np.int64)
        else:
            offsets = np.cumsum([0] + [len(v.bp.points) for v in views])
            pts = np.concatenate([v.bp.points for v in views])
            pixels = np.concatenate([v.bp.pixels for v in views])
            fate = np.concatenate([v.fate for v in views])
            idx = np.concatenate([v.near + o for v, o in zip(views, offsets, strict=False)])
            view = np.repeat(np.arange(len(views)), [len(v.bp.points) for v in views])
        stamp = min(v.stamp for v in views)
        lap("influence_crop")

        cl = euclidean_clusters(
            np.take(pts, idx, axis=0), self.cluster_cell, self.min_cluster_points
        )
        cluster = np.full(len(pts), -1, dtype=np.int64)
        cluster[idx] = cl.labels
        fate[idx] = np.where(cl.labels >= 0, KEPT, NOISE)
        members = [idx[cl.labels == k] for k in range(cl.count)]
        lap("clustering")

        shadows: list[NDArray[np.int64]] = []
        if self.occlusion:
            members, shadows = self._shadows(members, pts, view, views, fate, cluster, idx, lap)

        obstacles = []
        clouds = [np.take(pts, m, axis=0) for m in members]
        centroids = np.array([[c[:, j].mean() for j in range(3)] for c in clouds]).reshape(-1, 3)
        near = None
        if self.near_radius is not None:
            near = self._near_centroids(clouds, fate, members, views[0].q)
        velocities, ids = self.tracker.update(centroids, stamp, near)
        res = self.octree_resolution
        for k in range(len(members)):
            cloud, octree = clouds[k], None
            if self.occlusion:
                kept = cloud[fate[members[k]] == KEPT]
                cells = shadows[k]
                if len(cells):  # interior shadow cells change no distance: boundary only
                    outer, first, occ = _boundary_and_first(np.floor(kept * (1.0 / res)), cells)
                    shadows[k], cells = cells[first], cells[outer]
                    if occ is not None:  # the cells of the cloud below, in octree_of's order
                        octree = coal.makeOctree(cell_centres(occ, res), res)
                cloud = np.concatenate([kept, cell_centres(cells, res)])
            obstacles.append(
                Obstacle(
                    octree_of(cloud, res) if octree is None else octree,
                    pin.SE3.Identity(),
                    centroids[k].copy(),
                    velocities[k].copy(),
                    cloud,
                    res,
                    f"cluster {ids[k]}",
                    float(stamp),
                    _bounds(cloud, res),
                )
            )
        if self.unseen == "occupied":  # what no camera sees is not free
            obstacles += self.unseen_space.obstacles(stamp)
        lap("octree")
        timings["total"] = (time.perf_counter() - t_start) * 1e3
        shadow_points = cell_centres(np.concatenate(shadows), res) if shadows else np.zeros((0, 3))
        v0 = views[0]
        return PerceptionResult(
            obstacles, pts, pixels, fate, cluster, v0.q, self.body.elements(v0.q), float(stamp),
            timings, sum(v.bp.n_invalid for v in views), sum(v.bp.n_no_measurement for v in views),
            sum(v.bp.n_out_of_range for v in views), view, shadow_points,
        )  # fmt: skip

    def _view(self, k: int, depth, stamp, joints, lap) -> _View:
        """Stages 1–4 of camera k's frame: points, fates and the candidates for clustering."""
        camera = self.cameras[k]
        plausibility = warn_if_implausible(depth, stamp, camera, self.depth_scale, stacklevel=5)
        bg, scale = self.background[k] if self.background else None, self.depth_scale
        if bg is not None:  # the static background's minimum-range rule (rule 2)
            filled = bg.fill(camera, depth, scale)
            depth, scale = filled.depth, None
        stamp = float(stamp)  # a finite time: checked by warn_if_implausible
        q = self.configuration_at(stamp, joints)
        ws = self.workspace
        assert ws is not None
        if fast.enabled():
            # one pass: back-projection and the workspace test (the crop lap is the rest)
            bp, inside, p_in = camera.back_project_in_ball(
                depth, ws.centre, ws.radius, ws.floor_z, scale
            )
            pts = bp.points
            lap("back_project")
        else:
            bp = camera.back_project(depth, scale)
            pts = bp.points
            lap("back_project")
            inside = ws.indices(pts)
            p_in = np.take(pts, inside, axis=0)
        fate = np.full(len(pts), OUTSIDE_WORKSPACE, dtype=np.int8)
        if bg is not None:  # rule 1: background points are no candidates; raw pixel counts
            bp = bp._replace(n_invalid=bp.n_invalid + filled.n_invalid,
                             n_no_measurement=bp.n_no_measurement + filled.n_zero)  # fmt: skip
            is_bg = bg.matches(np.take(depth.reshape(-1), bp.pixels[inside]), bp.pixels[inside])
            fate[inside[is_bg]] = BACKGROUND
            inside, p_in = inside[~is_bg], p_in[~is_bg]
        lap("workspace_crop")

        groups = c_all = None
        units = self._units_at(q) if self.occlusion else None
        if units is not None and not len(units[5]) and np.array_equal(units[3], units[4]):
            # capsule units: their clearance up to the casters' limit is c, in one pass
            c_all = self._clearance_bound(p_in, q, self.candidate_limit)
            robot = c_all <= self.body.margin
            near = ~robot & (c_all <= self.eta_lim)
        else:
            if self.tile > 0 and not self.body.compiled:  # the compiled filter needs no tiles
                v, u = np.divmod(bp.pixels[inside], camera.width)
                groups = (v // self.tile) * (camera.width // self.tile + 1) + u // self.tile
            robot, near = self.body.classify(p_in, q, self.eta_lim, groups)
        fate[inside[robot]] = ROBOT_REMOVED
        lap("self_filter")

        fate[inside[~robot & ~near]] = OUTSIDE_INFLUENCE
        cand = inside[near]
        z = inner = start = None
        if self.occlusion:
            # beyond η_lim, the points whose shadows can reach it cast shadows too
            if len(self.cameras) > 1:
                z = camera.depth_in_metres(depth, scale)
            far = np.flatnonzero(~robot & ~near)
            if c_all is None:
                c_all = np.zeros(len(p_in))
                c_all[far] = self._clearance_bound(np.take(p_in, far, axis=0), q,
                                                   self.candidate_limit)  # fmt: skip
            caster = c_all[far] <= self.candidate_limit
            # the candidates in point order: the near points and the casters beyond η_lim
            chosen = near.copy()
            chosen[far[caster]] = True
            pick = np.flatnonzero(chosen)
            cand = inside[pick]
            inner = near[pick]
            start = np.maximum(c_all[pick] - self._near_cell - 1e-9, 0.0)
            start[inner] = 0.0
        lap("influence_crop")  # not in the next camera's back_project
        return _View(bp, fate, cand, q, stamp, z, inner, start, plausibility)

    def _near_centroids(self, clouds, fate, members, q):
        """Each cluster's near part at θ = q: (m, n̂), both (K, 3); NaN rows for a cluster
        without kept points.

        c(p) is the clearance (its lower bound, :meth:`_clearance_bound`). The front f is
        the mean of the kept points with c ≤ min c + ``_FRONT_BAND`` (one point alone jumps
        over a face as noise changes which is closest); m is the centroid of the kept points
        within :attr:`near_radius` of f (of the band's points where none is), and
        n̂ = −∇c(f)/‖∇c(f)‖ (central differences) the direction from f toward the robot.
        """
        kept = clouds
        if self.occlusion:
            kept = [c[fate[m] == KEPT] for c, m in zip(clouds, members, strict=True)]
        m_out, n_out = np.full((len(kept), 3), np.nan), np.full((len(kept), 3), np.nan)
        sizes = [len(p) for p in kept]
        if not sum(sizes):
            return m_out, n_out
        cap = self.eta_lim + self.near_radius
        cl = np.split(self._clearance_bound(np.concatenate(kept), q, cap), np.cumsum(sizes)[:-1])
        r2 = self.near_radius**2
        fronts = []
        for k, (pts, c) in enumerate(zip(kept, cl, strict=True)):
            if len(pts):
                band = c <= c.min() + _FRONT_BAND
                f = pts[band].mean(axis=0)
                ball = np.einsum("ij,ij->i", pts - f, pts - f) <= r2
                # a front band split in parts far apart has no point near its mean: the band
                m_out[k] = pts[ball if ball.any() else band].mean(axis=0)
                fronts.append((k, f))
        h = 1e-4
        probe = np.array([f + s * h * e for _, f in fronts for e in np.eye(3) for s in (1, -1)])
        g = self._clearance_bound(probe, q, cap + h).reshape(-1, 3, 2)
        grad = (g[:, :, 0] - g[:, :, 1]) / (2 * h)
        norm = np.linalg.norm(grad, axis=1)
        for (k, _), gk, nk in zip(fronts, grad, norm, strict=True):
            if nk > 0.5:  # |∇c| = 1 off the elements' axes and ridges
                n_out[k] = -gk / nk
        return m_out, n_out

    @property
    def _near_cell(self) -> float:
        """T₀ = η_lim + two cell half-diagonals: a point farther from the robot is in no
        kept cell (cells are kept when their centre is within η_lim + a half-diagonal)."""
        return self.eta_lim + 2.0 * self.half_diagonal

    def _units_at(self, q):
        """The compiled filter's units at q (segments, outer radii), or None (cached per q)."""
        if not self.body.compiled:
            return None
        cache = getattr(self, "_units_cache", None)
        if cache is None or not np.array_equal(cache[0], q):
            cache = (np.array(q, dtype=np.float64), self.body._kernel_units(q))
            self._units_cache = cache
        return cache[1]

    def _clearance_bound(
        self, points: NDArray[np.float64], q: NDArray[np.float64], cap: float
    ) -> NDArray[np.float64]:
        """A lower bound c_lb ≤ c of the clearance where it is ≤ ``cap`` (else > cap), (N,).

        Compiled: the distance to the capsules of the elements' outer radii; numpy: c.
        The shadow of a point p starts to matter at t₀ = max(0, c_lb(p) − T₀) along its ray
        (T₀ = η_lim + two cell half-diagonals): c is 1-Lipschitz, so p + t û has
        c ≥ c(p) − t, and for t < t₀ the cells there (centre within η_lim + a half-diagonal
        kept) are cropped anyway.
        """
        if not len(points):
            return np.zeros(0)
        units = self._units_at(q)
        if units is not None:
            la, lu, linv, _, lrs, *_ = units
            return _shadow_kernels.clearance_lower_bound(
                np.ascontiguousarray(points), la, lu, linv, np.ascontiguousarray(lrs), cap
            )
        return self.body.clearance(points, q)

    def _shadows(self, members, pts, view, views, fate, cluster, idx, lap):
        """Shadow cells of each cluster (kept, not cleared, in influence); fates of the
        points beyond η_lim. Returns the clusters that still make an obstacle and their
        shadow cells (integer keys k, (M, 3)).

        One walk per camera over the points of every cluster (labelled by cluster), one
        influence crop and one clearing test per pair of cameras over all the cells; each
        cell is judged on its own, so this is the per-cluster definition, batched.
        """
        ws = self.workspace
        assert ws is not None
        res = self.octree_resolution
        hd = self.half_diagonal
        n_views = len(views)
        inner_all = np.zeros(len(pts), dtype=bool)
        start_all = np.zeros(len(pts))
        offset = 0
        for vw in views:
            inner_all[vw.near + offset] = vw.inner
            start_all[vw.near + offset] = vw.start
            offset += len(vw.bp.points)
        order = np.concatenate(members) if members else np.zeros(0, dtype=np.int64)
        lab = np.repeat(np.arange(len(members)), [len(m) for m in members])
        parts_c, parts_l = [], []
        for k, vw in enumerate(views):
            mine = order if n_views == 1 else order[view[order] == k]
            mine_l = lab if n_views == 1 else lab[view[order] == k]
            if not len(mine):
                continue
            p_k, units = np.take(pts, mine, axis=0), self._units_at(vw.q)
            if ok := units is not None:  # the walk and the influence crop in one call
                la, lu, linv, lr, lrs, c_s, r_s, first = units
                sc, sl, ok = _shadow_kernels.traverse_kernel(
                    p_k, mine_l, self.cameras[k].pose.translation, self.shadow_depth_m,
                    ws.centre, ws.radius, ws.floor_z, start_all[mine], np.full(len(mine), np.inf),
                    1.0 / res, _MAX_CELLS, la, lu, linv, lrs, self._near_cell, lr, c_s, r_s,
                    first, self.body.margin, self.eta_lim + hd,
                )  # fmt: skip
            if not ok:  # the definition: the shadow cells, then the body filter's crop
                sc, sl = shadow_cells(
                    p_k, self.cameras[k].pose.translation, self.shadow_depth_m, res,
                    centre=ws.centre, radius=ws.radius, floor_z=ws.floor_z,
                    start=start_all[mine], labels=mine_l,
                )  # fmt: skip
                keep = self.body.classify(cell_centres(sc, res), vw.q, self.eta_lim + hd)[1]
                sc, sl = sc[keep], sl[keep]
            centres = cell_centres(sc, res)
            for j, other in enumerate(views):
                if j == k or other.depth is None or not len(centres):
                    continue
                dt = abs(other.stamp - vw.stamp)
                if dt > self.clear_max_age_s:
                    continue
                rho = self.clear_speed * dt  # motion: any direction; noise: along b's rays
                free = seen_free(
                    centres, 0.5 * res + rho, self.cameras[j], other.depth,
                    self.clear_noise_m, self.clear_pixel_margin,
                )  # fmt: skip
                sc, sl, centres = sc[~free], sl[~free], centres[~free]
            parts_c.append(sc)
            parts_l.append(sl)
        # each view's cells are grouped by cluster: the union per cluster (a cell seen in
        # the shadow of two views repeats; the octree stage keeps its first row)
        bounds = [np.searchsorted(sl, np.arange(len(members) + 1)) for sl in parts_l]
        fate[order[~inner_all[order]]] = OUTSIDE_INFLUENCE  # only a shadow's origin
        kept_members, cells_out = [], []
        for k, m in enumerate(members):
            mine = [sc[b[k] : b[k + 1]] for sc, b in zip(parts_c, bounds, strict=True)]
            mc = mine[0] if len(mine) == 1 else np.concatenate(mine or [np.zeros((0, 3), int)])
            if len(mc) or inner_all[m].any():
                kept_members.append(m)
                cells_out.append(mc)
            else:
                cluster[m] = -1
        fate[idx[~inner_all[idx] & (fate[idx] == NOISE)]] = OUTSIDE_INFLUENCE
        # renumber the clusters that remain; points beyond η_lim belong to none
        for new, m in enumerate(kept_members):
            cluster[m] = np.where(fate[m] == KEPT, new, -1)
        lap(SHADOW_STAGE)
        return kept_members, cells_out


class _View(NamedTuple):
    """Stages 1–4 of one camera's frame: its back-projection, the fate of each point, the
    candidates for clustering (``near``, point indices) and, with occlusion, the frame in
    metres (several cameras), which candidates are within η_lim (``inner``) and where their
    shadows start to matter (``start`` [m])."""

    bp: BackProjection
    fate: NDArray[np.int8]
    near: NDArray[np.int64]
    q: NDArray[np.float64]
    stamp: float
    depth: NDArray[np.float64] | None
    inner: NDArray[np.bool_] | None
    start: NDArray[np.float64] | None
    plausibility: object
