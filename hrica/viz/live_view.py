r"""The MeshCat live view: robot, point cloud, repulsion vectors, reference, camera, humans.

Every ``show_*`` method sends its layer at once; :meth:`LiveView.update` takes the same data
for a whole frame and is throttled to ``rate_hz``, so a 500 Hz control loop can call it on
every cycle: when less than ``1/rate_hz`` has passed since the last frame it returns
``False`` after one clock read. A drawn frame costs one MeshCat message per robot visual
(its placement) plus one per changed layer: each dynamic layer (all link arrows, all witness
segments, all human capsules ...) is a single mesh or line set rebuilt with numpy — several
milliseconds, too long for a 2 ms control cycle.

So by default (``background=True``) the drawing happens in a worker process
(:mod:`hrica.viz.background`): :meth:`LiveView.update` only copies the frame's arrays and
hands them over without waiting; the worker draws the latest frame and drops (merges) frames
it had no time for. The ``show_*`` methods and :meth:`LiveView.static_html` run in the
worker too, in order with the frames, and wait for it (their errors are raised in the
caller); an error in a frame handed over by ``update()`` is raised by the next ``update()``
or :meth:`LiveView.flush`. ``background=False`` draws in the caller's thread.

Layers live at separate MeshCat paths (toggle them in the browser's "Open Controls" tree, or
with :meth:`LiveView.set_visible`): ``robot``, ``cloud/obstacle``, ``cloud/robot``,
``cloud/outside_workspace``, ``cloud/outside_influence``, ``repulsion/links``,
``repulsion/ee``, ``reference``, ``camera``, ``humans``, ``spheres``, ``shadow`` (the
occlusion shadow volume, :mod:`hrica.viz.shadow`).

Repulsion (paper §IV, eqs 12–16): at each link's witness point p_i (the point of the link
closest to the obstacle, at distance η_i) an arrow along the repulsive direction −∇η with
length ``arrow_scale · magnitude``, the witness segment to the obstacle's closest point, both
coloured by η_i against η_lim (:func:`~hrica.viz.distance_colour`: green at η ≥ η_lim, red
at contact). The end-effector repulsive velocity f_r is a magenta arrow of length
``ee_scale · ‖f_r‖`` at the end effector.
"""

from __future__ import annotations

import contextlib
import functools
import io
import os
import time
import webbrowser
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from .._closing import ClosesOnExit
from .._validation import as_points, as_vector, positive, positive_int
from ..exceptions import InvalidParameterError
from ..perception.spheres import link_spheres
from ..robots.robot import Robot
from ..state import RobotState
from .background import DrawingWorker, FrameCounts
from .cloud_layers import CLOUD_LAYERS, split_cloud
from .colours import (
    EE_REPULSION_COLOUR,
    LAYER_COLOURS,
    REFERENCE_COLOUR,
    cluster_colours,
    distance_colour,
    hex_colour,
)
from .human_meshes import HumanMeshes
from .recorder import Recorder, RecordingInfo, load_visuals
from .server import MeshcatServer, ViewerError
from .shapes import (
    TriangleMesh,
    arrow_mesh,
    capsule_mesh,
    frustum_segments,
    merge_meshes,
    sphere_mesh,
)

__all__ = ["LAYERS", "LiveView"]

#: Switchable layers (MeshCat paths under ``/meshcat``).
LAYERS: tuple[str, ...] = (
    "robot",
    *(f"cloud/{layer}" for layer in CLOUD_LAYERS),
    "repulsion/links",
    "repulsion/ee",
    "reference",
    "camera",
    "humans",
    "spheres",
    "constraints",
    "shadow",
)

HUMAN_COLOUR = (0.96, 0.76, 0.62)
SPHERE_COLOUR = (0.30, 0.60, 1.00)
CAMERA_COLOUR = (0.0, 1.0, 1.0)


def _f32(a: NDArray) -> NDArray[np.float32]:
    return np.ascontiguousarray(np.asarray(a, dtype=np.float32).T)


def _mesh_object(mesh: TriangleMesh, *, lit: bool, opacity: float = 1.0) -> mg.Mesh:
    geometry = mg.TriangularMeshGeometry(mesh.vertices, mesh.faces, color=mesh.colours)
    kind = mg.MeshLambertMaterial if lit else mg.MeshBasicMaterial
    material = kind(vertexColors=True, opacity=opacity, transparent=opacity < 1.0)
    return mg.Mesh(geometry, material)


_F = TypeVar("_F", bound=Callable[..., Any])


def _in_worker(method: _F) -> _F:
    """Run ``method`` in the drawing worker when the view draws in the background."""

    @functools.wraps(method)
    def forward(self: LiveView, *args: Any, **kwargs: Any) -> Any:
        if self._worker is not None:
            return self._worker.call(method.__name__, *args, **kwargs)
        self._check_open()
        return method(self, *args, **kwargs)

    return forward  # type: ignore[return-value]


def _segments_object(points: NDArray, colours: NDArray) -> mg.LineSegments:
    return mg.LineSegments(
        mg.PointsGeometry(_f32(points), _f32(colours)),
        mg.LineBasicMaterial(vertexColors=True, linewidth=2),
    )


#: The frame layers of :meth:`LiveView.update`: the method drawing each, and how its value is
#: passed (``*``: a tuple of arguments, a cloud's layer mapping as one; ``**``: keywords).
_LAYERS = {
    "q": ("show_robot", ""),
    "cloud": ("show_cloud", "*"),
    "link_repulsion": ("show_link_repulsion", "**"),
    "ee_repulsion": ("show_ee_repulsion", "*"),
    "humans": ("show_humans", ""),
    "reference": ("show_reference", "*"),
    "human_poses": ("show_human_meshes", ""),
    "constraints": ("show_constraints", ""),
    "shadow": ("show_shadow", "*"),
}


class LiveView(ClosesOnExit):
    """A MeshCat view of a robot and what the avoidance controller sees.

    Args:
        robot: The robot to draw (its ``visual_model``: capsules for the DIA10, meshes for the
            example-robot-data arms).
        zmq_url: Connect to a running MeshCat server (e.g. ``"tcp://127.0.0.1:6000"``) instead
            of starting one.
        host: Address the started server listens on; loopback by default, ``"0.0.0.0"``
            exposes the viewer to the network (an explicit choice).
        open: Open the page in the default web browser.
        rate_hz: Maximum rate of :meth:`update` frames [Hz] (> 0).
        show_spheres: Also draw the paper's sphere decomposition of the collision capsules
            (λ = ``sphere_lambda`` intervals per link) with each robot pose.
        sphere_lambda: λ of the sphere decomposition (positive integer).
        arrow_scale: Drawn length of a link arrow per unit of repulsive magnitude [m].
        ee_scale: Drawn length of the f_r arrow per m/s [m/(m/s)].
        max_points: Cloud points drawn per layer at most (evenly subsampled above).
        point_size: Drawn size of a cloud point [m].
        robot_colour: RGBA overriding the colours of the robot's visuals; None keeps them.
        background: Draw in a worker process (:mod:`hrica.viz.background`): ``update()``
            hands the frame over and returns in microseconds. False draws in the caller's
            thread (the worker's own view does).

    Raises:
        InvalidParameterError: A parameter is outside its domain.
        ViewerError: The server could not be started or reached.
    """

    def __init__(
        self,
        robot: Robot,
        *,
        zmq_url: str | None = None,
        host: str = "127.0.0.1",
        open: bool = False,
        rate_hz: float = 30.0,
        show_spheres: bool = False,
        sphere_lambda: int = 3,
        arrow_scale: float = 0.3,
        ee_scale: float = 1.0,
        max_points: int = 20_000,
        point_size: float = 0.012,
        robot_colour: Sequence[float] | None = None,
        background: bool = True,
    ) -> None:
        self.robot = robot
        self._worker: DrawingWorker | None = None
        self.vis: meshcat.Visualizer | None = None
        """The MeshCat visualizer (None when drawing in the background: it is the worker's)."""
        self.rate_hz = positive(rate_hz, "rate_hz")
        self._period = 1.0 / self.rate_hz
        self.arrow_scale = positive(arrow_scale, "arrow_scale")
        self.ee_scale = positive(ee_scale, "ee_scale")
        self.point_size = positive(point_size, "point_size")
        self.max_points = positive_int(max_points, "max_points")
        self.sphere_lambda = positive_int(sphere_lambda, "sphere_lambda (λ)")
        self.show_spheres_with_robot = bool(show_spheres)
        self._server: MeshcatServer | None = None
        if zmq_url is None:
            self._server = MeshcatServer(host)
            zmq_url = self._server.zmq_url
        self._last_frame = -np.inf
        self._frames_drawn = 0
        self._human_meshes: HumanMeshes | None = None
        self._human_mesh_slots = 0
        self._state: RobotState | None = None
        self._robot_data = robot.model.createData()
        self._visual_data = pin.GeometryData(robot.visual_model)
        self._visual_scales = [
            np.asarray(go.meshScale, dtype=float) for go in self.robot.visual_model.geometryObjects
        ]
        self.recorder: Recorder | None = None
        """The :class:`~hrica.viz.Recorder` fed by :meth:`update`, or None."""
        if background:
            options = dict(
                rate_hz=rate_hz, show_spheres=show_spheres, sphere_lambda=sphere_lambda,
                arrow_scale=arrow_scale, ee_scale=ee_scale, max_points=max_points,
                point_size=point_size, robot_colour=robot_colour,
            )  # fmt: skip
            try:
                self._worker = DrawingWorker(robot, zmq_url, options)
            except ViewerError:
                self.close()
                raise
            self._url = str(self._worker.info["url"])
            self._zmq_url = str(self._worker.info["zmq_url"])
            self.visual_paths: list[str] = list(self._worker.info["visual_paths"])
            """MeshCat paths of the robot's visuals (relative to ``/meshcat``)."""
            if open:
                webbrowser.open(self.url, new=2)
            return
        try:
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL
                self.vis = meshcat.Visualizer(zmq_url=zmq_url)
        except Exception as exc:  # zmq errors
            self.close()
            raise ViewerError(f"cannot connect to the MeshCat server at {zmq_url}: {exc}") from exc
        self._url = str(self.vis.url())
        self._zmq_url = str(self.vis.window.zmq_url)
        self._present: set[str] = set()
        self._reference_key: bytes | None = None
        self._load_robot(robot_colour)
        self.show_robot(robot.q_home)
        if open:
            webbrowser.open(self.url, new=2)

    # ---------------------------------------------------------------- lifecycle
    @property
    def url(self) -> str:
        """Address of the viewer page, e.g. ``http://127.0.0.1:7000/static/``."""
        return self._url

    @property
    def zmq_url(self) -> str:
        """ZeroMQ address of the server (to share it with another :class:`LiveView`)."""
        return self._zmq_url

    @property
    def background(self) -> bool:
        """Whether frames are drawn by a worker process."""
        return self._worker is not None

    @property
    def worker_pid(self) -> int | None:
        """Process id of the drawing worker (None when drawing in the caller's thread)."""
        return None if self._worker is None else self._worker.pid

    @property
    def server_pid(self) -> int | None:
        """Process id of the MeshCat server this view started (None if it connected to one)."""
        return None if self._server is None else self._server.pid

    @property
    def frame_counts(self) -> FrameCounts:
        """Frames handed to the worker, drawn by it and merged (dropped); in the caller's
        thread every frame is drawn."""
        if self._worker is not None:
            return self._worker.counts
        return FrameCounts(self._frames_drawn, self._frames_drawn, 0, 0)

    def flush(self, timeout: float = 60.0) -> None:
        """Wait until every frame handed over by :meth:`update` is drawn (no-op in the
        caller's thread).

        Raises:
            Exception: The error of a frame that failed to draw in the worker.
            ViewerError: The worker has exited or did not answer within ``timeout`` [s].
        """
        if self._worker is not None:
            self._worker.flush(timeout)

    def _check_open(self) -> None:
        if self._worker is None and self.vis is None:
            raise ViewerError("the live view is closed")

    def close(self) -> None:
        """Draw the pending frame, stop the worker, close the connection and stop the server
        if this view started it (idempotent)."""
        if getattr(self, "_worker", None) is not None:
            self._worker.close()
            self._worker = None
        if getattr(self, "vis", None) is not None:
            self.vis.window.zmq_socket.close(linger=0)
            self.vis = None  # type: ignore[assignment]
        if self._server is not None:
            self._server.close()
            self._server = None

    @_in_worker
    def drawn_paths(self) -> list[str]:
        """MeshCat paths (relative to ``/meshcat``) that hold a dynamic layer's object now."""
        return sorted(self._present)

    @_in_worker
    def static_html(self) -> str:
        """The current scene as a standalone HTML page (``vis.static_html()``)."""
        return str(self.vis.static_html())

    # ---------------------------------------------------------------- robot
    def _load_robot(self, colour: Sequence[float] | None) -> None:
        rgba = None if colour is None else list(np.asarray(colour, float))
        self.visual_paths = load_visuals(self.vis, self.robot, rgba)
        """MeshCat paths of the robot's visuals (relative to ``/meshcat``)."""
        self._visual_nodes = [self.vis[path] for path in self.visual_paths]

    def visual_transforms(self, q: ArrayLike) -> list[NDArray[np.float64]]:
        """Placements (4, 4) of the robot's visuals at θ = ``q`` (mesh scale applied)."""
        q = as_vector(q, self.robot.nq, "q")
        pin.forwardKinematics(self.robot.model, self._robot_data, q)
        pin.updateGeometryPlacements(
            self.robot.model, self._robot_data, self.robot.visual_model, self._visual_data
        )
        out = []
        for k, scale in enumerate(self._visual_scales):
            t = self._visual_data.oMg[k].homogeneous.copy()
            t[:3, :3] *= scale[None, :]
            out.append(t)
        return out

    @_in_worker
    def show_robot(self, q: ArrayLike) -> None:
        """Pose the robot at θ = ``q`` (shape (n,) [rad]); with ``show_spheres``, its spheres."""
        for node, t in zip(self._visual_nodes, self.visual_transforms(q), strict=True):
            node.set_transform(t)
        if self.show_spheres_with_robot:
            centres, radii = self.robot_spheres(q)
            self.show_spheres(centres, radii)

    def robot_spheres(self, q: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Sphere decomposition (§V-B steps 3–5) of the collision capsules at ``q``.

        Returns:
            Centres, shape (S, 3) [m], and radii r_s, shape (S,) [m].
        """
        if self._state is None:
            self._state = RobotState(self.robot, q)
        else:
            self._state.update(q)
        centres, radii = [], []
        for cap in self._state.capsules():
            if cap.length == 0.0:
                centres.append(cap.a[None, :])
                radii.append([cap.radius])
                continue
            s = link_spheres(cap.a, cap.b, cap.radius, self.sphere_lambda)
            centres.append(s.centres)
            radii.append(np.full(len(s.centres), s.radius))
        return np.concatenate(centres), np.concatenate(radii)

    # ---------------------------------------------------------------- generic layers
    def _set(self, path: str, obj: Any) -> None:
        """Draw ``obj`` at ``path``; None deletes what is there."""
        if obj is None:
            if path in self._present:
                self.vis[path].delete()
                self._present.discard(path)
            return
        self.vis[path].set_object(obj)
        self._present.add(path)

    def _set_mesh(self, layer: str, mesh: TriangleMesh, *, lit: bool, opacity: float = 1.0) -> None:
        obj = _mesh_object(mesh, lit=lit, opacity=opacity) if len(mesh.faces) else None
        self._set(f"{layer}/geom", obj)

    def _set_segments(self, path: str, points: NDArray, colours: NDArray) -> None:
        self._set(path, _segments_object(points, colours) if len(points) else None)

    @_in_worker
    def set_visible(self, layer: str, visible: bool) -> None:
        """Show or hide a layer (one of :data:`LAYERS`), as the browser's tree checkbox does."""
        if layer not in LAYERS:
            raise InvalidParameterError(f"unknown layer {layer!r}; layers: {', '.join(LAYERS)}")
        self.vis[layer].set_property("visible", bool(visible))

    @_in_worker
    def set_camera_view(self, eye: ArrayLike, target: ArrayLike) -> None:
        """Put the browser's camera at ``eye`` looking at ``target`` (world, shape (3,) [m])."""
        eye = as_vector(eye, 3, "eye", InvalidParameterError)
        target = as_vector(target, 3, "target", InvalidParameterError)
        t = np.eye(4)
        t[:3, 3] = target
        self.vis["/Cameras/default"].set_transform(t)
        d = eye - target  # the camera lives in a y-up frame rotated +90° about x
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(d[0]), float(d[2]), float(-d[1])]
        )

    # ---------------------------------------------------------------- cloud
    def _subsample(self, points: NDArray, *others: NDArray) -> tuple[NDArray, ...]:
        if len(points) <= self.max_points:
            return (points, *others)
        idx = np.linspace(0, len(points) - 1, self.max_points).astype(np.int64)
        return (points[idx], *(o[idx] for o in others))

    @_in_worker
    def show_cloud(
        self,
        points: ArrayLike | Mapping[str, ArrayLike],
        labels: ArrayLike | None = None,
        *,
        cluster_ids: ArrayLike | None = None,
    ) -> None:
        """Draw the point cloud, one switchable layer per filter decision.

        Either ``points`` (N, 3) [m] with ``labels`` (N,) int (cluster id ≥ 0 for a kept
        obstacle point, else −fate (:class:`~hrica.perception.PointFate`, see
        :func:`~hrica.viz.cloud_labels`)), or a mapping layer name → points (N_k, 3)
        with optional ``cluster_ids`` for the ``"obstacle"`` layer. A layer left out of the
        mapping is cleared. Kept points get one colour per cluster.
        """
        layers = split_cloud(points, labels, cluster_ids=cluster_ids)
        for name in CLOUD_LAYERS:
            pts, ids = layers[name]
            path = f"cloud/{name}/points"
            if len(pts) == 0:
                self._set(path, None)
                continue
            pts, ids = self._subsample(pts, ids)
            if name == "obstacle":
                rgb = cluster_colours(ids)
            else:
                rgb = np.tile(LAYER_COLOURS[name], (len(pts), 1))
            geometry = mg.PointsGeometry(_f32(pts), _f32(rgb))
            self._set(path, mg.Points(geometry, mg.PointsMaterial(size=self.point_size)))

    @_in_worker
    def show_shadow(self, centres: ArrayLike, resolution: float = 0.02) -> None:
        """Draw the shadow volume: the surface of the cells holding ``centres`` (N, 3) [m]
        (:attr:`PerceptionResult.shadow <hrica.perception.PerceptionResult>`) of side
        ``resolution`` [m] (:func:`~hrica.viz.shadow.shadow_mesh`); none clears the layer."""
        from .shadow import shadow_mesh

        self._set_mesh("shadow", shadow_mesh(centres, resolution), lit=True, opacity=0.35)

    # ---------------------------------------------------------------- repulsion
    @_in_worker
    def show_link_repulsion(
        self,
        witness_link: ArrayLike,
        witness_obstacle: ArrayLike,
        directions: ArrayLike,
        magnitudes: ArrayLike,
        distances: ArrayLike,
        eta_lim: float,
    ) -> None:
        """Draw each link's repulsion: an arrow at its witness point and the witness segment.

        Row i describes link i: ``witness_link`` p_i and ``witness_obstacle`` o_i (shape
        (L, 3) [m]) are the closest points on the link and on the obstacle, η_i =
        ``distances[i]`` [m]; the arrow starts at p_i along ``directions[i]`` (the repulsive
        direction −∇η, normalised here) with length ``arrow_scale · magnitudes[i]``. Colours
        show η_i against ``eta_lim`` (green at η ≥ η_lim, red at contact). A row with
        η = +inf (nothing within range) is skipped, its witness points may then be NaN; the
        witness segment is drawn for η < η_lim only.
        """
        dist = np.atleast_1d(np.asarray(distances, dtype=float))
        if dist.ndim != 1 or np.isnan(dist).any():
            raise InvalidParameterError(f"distances must be a (L,) array without NaN, got {dist}")
        rows = np.isfinite(dist)
        n = len(dist)
        mag = np.atleast_1d(np.asarray(magnitudes, dtype=float))
        if mag.shape != (n,):
            raise InvalidParameterError(f"magnitudes must have shape ({n},), got {mag.shape}")
        p, o, d = (
            as_points(np.asarray(a, dtype=float).reshape(n, 3)[rows], name)
            if np.size(a) == 3 * n
            else as_points(a, name, n)  # raises with the shape that was given
            for a, name in (
                (witness_link, "witness_link"),
                (witness_obstacle, "witness_obstacle"),
                (directions, "directions"),
            )
        )
        m = mag[rows]
        if not np.all(np.isfinite(m)) or (m < 0).any():
            raise InvalidParameterError(f"magnitudes must be finite and >= 0, got {mag.tolist()}")
        rgb = distance_colour(dist[rows], eta_lim)
        norm = np.linalg.norm(d, axis=1)
        if ((norm == 0) & (m > 0)).any():
            raise InvalidParameterError("a link with a non-zero magnitude has a zero direction")
        unit = d / np.where(norm > 0, norm, 1.0)[:, None]
        self._set_mesh(
            "repulsion/links/arrows",
            arrow_mesh(p, unit * (self.arrow_scale * m)[:, None], rgb),
            lit=False,
        )
        near = dist[rows] < eta_lim  # segments of links inside the influence range only
        seg = np.stack([p[near], o[near]], axis=1).reshape(-1, 3)
        self._set_segments("repulsion/links/segments", seg, np.repeat(rgb[near], 2, axis=0))

    @_in_worker
    def show_constraints(self, picture: Any) -> None:
        """Draw the evasion layer's binding pairs and the tool's deviation (a
        :class:`~hrica.viz.constraints.ConstraintPicture`, see :mod:`hrica.viz.constraints`)."""
        from .constraints import draw_constraints

        draw_constraints(self, picture)

    @_in_worker
    def show_ee_repulsion(self, position: ArrayLike, f_r: ArrayLike) -> None:
        """Draw the end-effector repulsive velocity f_r (3,) [m/s] as an arrow at ``position``."""
        p = as_vector(position, 3, "position", InvalidParameterError)
        f = as_vector(f_r, 3, "f_r", InvalidParameterError)
        mesh = arrow_mesh(
            p, f * self.ee_scale, EE_REPULSION_COLOUR, shaft_radius=0.01, head_radius=0.025
        )
        self._set_mesh("repulsion/ee", mesh, lit=False)

    # ---------------------------------------------------------------- reference, camera, humans
    @_in_worker
    def show_reference(self, path: ArrayLike, target: pin.SE3) -> None:
        """Draw the reference path (M, 3) [m] as a yellow line and the target pose as a triad."""
        pts = as_points(path, "path")
        if not isinstance(target, pin.SE3):
            raise InvalidParameterError(
                f"target must be a pinocchio.SE3, got {type(target).__name__}"
            )
        key = pts.tobytes() + target.homogeneous.tobytes()
        if key == self._reference_key:
            return
        if len(pts) >= 2:
            rgb = np.tile(REFERENCE_COLOUR, (len(pts), 1))
            self.vis["reference/path"].set_object(
                mg.Line(
                    mg.PointsGeometry(_f32(pts), _f32(rgb)), mg.LineBasicMaterial(vertexColors=True)
                )
            )
        self.vis["reference/target"].set_object(mg.triad(0.15))
        self.vis["reference/target"].set_transform(target.homogeneous)
        self._reference_key = key

    @_in_worker
    def show_camera(
        self,
        pose: pin.SE3,
        fx: float,
        fy: float,
        width: int,
        height: int,
        range: float,
        *,
        cx: float | None = None,
        cy: float | None = None,
    ) -> None:
        """Draw a depth camera's viewing frustum (see :func:`~hrica.viz.frustum_segments`;
        ``cx``, ``cy``: the principal point [px], default the image centre)."""
        if not isinstance(pose, pin.SE3):
            raise InvalidParameterError(f"pose must be a pinocchio.SE3, got {type(pose).__name__}")
        for value, name in ((fx, "fx"), (fy, "fy"), (width, "width"), (height, "height"),
                            (range, "range")):  # fmt: skip
            positive(value, name)
        for value, name in ((cx, "cx"), (cy, "cy")):
            if value is not None:
                as_vector([value], 1, name, InvalidParameterError)  # a finite number
        seg = frustum_segments(pose, fx, fy, int(width), int(height), float(range), cx=cx, cy=cy)
        self._set_segments("camera/frustum", seg, np.tile(CAMERA_COLOUR, (len(seg), 1)))

    @_in_worker
    def show_humans(self, capsules: Sequence[Any]) -> None:
        """Draw human body parts as capsules.

        Args:
            capsules: Each an ``(a, b, radius)`` tuple (segment ends (3,) [m], radius [m]) or an
                object with ``a``, ``b``, ``radius`` attributes (e.g. :class:`hrica.Capsule`).
        """
        meshes = []
        for k, c in enumerate(capsules):
            a, b, r = (c.a, c.b, c.radius) if hasattr(c, "radius") else c
            a = as_vector(a, 3, f"capsules[{k}].a", InvalidParameterError)
            b = as_vector(b, 3, f"capsules[{k}].b", InvalidParameterError)
            meshes.append(capsule_mesh(a, b, positive(r, f"capsules[{k}].radius"), HUMAN_COLOUR))
        self._set_mesh("humans", merge_meshes(meshes), lit=True)

    @_in_worker
    def show_human_meshes(self, poses: Sequence[Any]) -> None:
        """Draw people with example-robot-data's ``human_description`` meshes.

        The meshes of a person are loaded once (≈ 3.5 MB through the server), then each call
        only poses them (see :class:`~hrica.viz.HumanMeshes`); people left out of a later
        call are hidden. They live in the ``humans`` layer, next to :meth:`show_humans`.

        Args:
            poses: Each a :class:`~hrica.scene.HumanPose` or a ``(placement, q)`` pair:
                standing frame (pin.SE3, origin on the floor, x facing, z up) and the 36
                joint angles of ``human.urdf`` [rad].

        Raises:
            InvalidParameterError: A pose is not a (pin.SE3, q) pair.
            ConfigurationError: A q does not have 36 entries.
            ModelLoadError: The meshes cannot be loaded.
        """
        if self._human_meshes is None:
            self._human_meshes = HumanMeshes()
        hm = self._human_meshes
        transforms = [hm.transforms(p) for p in poses]  # validate every pose first
        skin = mg.MeshLambertMaterial(color=hex_colour(HUMAN_COLOUR))
        for k, ts in enumerate(transforms):
            base = f"humans/meshes/{k}"
            if k >= self._human_mesh_slots:
                for i, path in enumerate(hm.mesh_paths):
                    self.vis[f"{base}/{i}"].set_object(
                        mg.StlMeshGeometry.from_file(str(path)), skin
                    )
                self._human_mesh_slots = k + 1
            self.vis[base].set_property("visible", True)
            for i, t in enumerate(ts):
                self.vis[f"{base}/{i}"].set_transform(t)
        for k in range(len(poses), self._human_mesh_slots):
            self.vis[f"humans/meshes/{k}"].set_property("visible", False)

    @_in_worker
    def show_spheres(self, centres: ArrayLike, radius: ArrayLike) -> None:
        """Draw spheres (paper §V-B): centres (S, 3) [m], radius scalar or (S,) [m]."""
        c = as_points(centres, "centres")
        r = np.broadcast_to(np.asarray(radius, dtype=float), (len(c),))
        if not np.all(np.isfinite(r)) or (r <= 0).any():
            raise InvalidParameterError(f"sphere radii must be finite and > 0, got {r.tolist()}")
        self._set_mesh(
            "spheres", sphere_mesh(c, r, SPHERE_COLOUR, sides=10, rings=4), lit=True, opacity=0.4
        )

    # ---------------------------------------------------------------- recording
    def record(self, **options: Any) -> Recorder:
        """Start recording: every frame drawn by :meth:`update` is also added to a
        :class:`~hrica.viz.Recorder` (``fps = rate_hz``; ``options`` go to the Recorder).

        Returns:
            The recorder; call its ``save_html(path)`` (or :meth:`save_html`) at the end.
        """
        options.setdefault("fps", self.rate_hz)
        options.setdefault("arrow_scale", self.arrow_scale)
        options.setdefault("ee_scale", self.ee_scale)
        options.setdefault("point_size", self.point_size)
        self.recorder = Recorder(self.robot, **options)
        return self.recorder

    def stop_recording(self) -> Recorder | None:
        """Stop feeding the recorder and return it (None if none was recording)."""
        rec, self.recorder = self.recorder, None
        return rec

    def save_html(self, path: str | os.PathLike[str]) -> RecordingInfo:
        """Save the current recording as a standalone animated HTML page (see :class:`Recorder`).

        Raises:
            InvalidParameterError: Nothing is being recorded.
        """
        if self.recorder is None:
            raise InvalidParameterError("not recording: call record() before save_html()")
        return self.recorder.save_html(path)

    # ---------------------------------------------------------------- throttled frame
    def due(self, now: float | None = None) -> bool:
        """Whether :meth:`update` would draw now (``1/rate_hz`` passed since the last frame)."""
        return (time.perf_counter() if now is None else now) - self._last_frame >= self._period

    def update(
        self,
        q: ArrayLike | None = None,
        *,
        cloud: tuple[Any, ...] | Mapping[str, ArrayLike] | None = None,
        link_repulsion: Mapping[str, Any] | None = None,
        ee_repulsion: tuple[ArrayLike, ArrayLike] | None = None,
        humans: Sequence[Any] | None = None,
        reference: tuple[ArrayLike, pin.SE3] | None = None,
        human_poses: Sequence[Any] | None = None,
        constraints: Any = None,
        force: bool = False,
        shadow: tuple[ArrayLike, float] | None = None,
    ) -> bool:
        """Draw one frame unless the previous one is less than ``1/rate_hz`` old.

        In the background (the default) the frame's arrays are copied and handed to the
        worker, which draws the latest frame it has: the call never waits for the drawing.
        With :meth:`record`, the frame is also added to the recording, in the caller's
        thread (≈ a forward kinematics pass).

        Args:
            q: Robot configuration θ (n,) [rad].
            cloud: ``(points, labels)`` or a layer mapping, as for :meth:`show_cloud`.
            link_repulsion: Keyword arguments of :meth:`show_link_repulsion`.
            ee_repulsion: ``(position, f_r)`` for :meth:`show_ee_repulsion`.
            humans: Capsules for :meth:`show_humans`.
            reference: ``(path, target)`` for :meth:`show_reference` (re-sent only on change).
            human_poses: People for :meth:`show_human_meshes` (``HumanPose`` or
                ``(placement, q)``); not recorded (recordings draw ``humans`` capsules).
            constraints: A picture for :meth:`show_constraints` (not recorded).
            force: Draw even if the last frame is recent.
            shadow: ``(centres, resolution)`` for :meth:`show_shadow` (not recorded).

        Returns:
            True if a frame was drawn (in the background: handed over), False if it was
            throttled (nothing else done).

        Raises:
            Exception: In the background, the error of an earlier frame that failed to draw
                (e.g. :class:`~hrica.exceptions.InvalidParameterError` for bad arrays).
        """
        now = time.perf_counter()
        if not force and now - self._last_frame < self._period:
            return False
        self._check_open()
        self._last_frame = now
        frame = dict(
            q=q, cloud=cloud, link_repulsion=link_repulsion, ee_repulsion=ee_repulsion,
            humans=humans, reference=reference, human_poses=human_poses,
            constraints=None if constraints is None else dict(constraints._asdict()),
        )  # fmt: skip
        if shadow is not None:
            frame["shadow"] = shadow
        if self._worker is not None:
            self._worker.submit(frame)
        else:
            self._draw(**frame)
        if self.recorder is not None:
            self.recorder.add_frame(
                q, cloud=cloud, link_repulsion=link_repulsion, ee_repulsion=ee_repulsion,
                humans=humans,
            )  # fmt: skip
        return True

    def _draw(self, **layers: Any) -> None:
        """Draw the layers of one frame (:meth:`update`'s keywords) in this process, in the
        order of :data:`_LAYERS` (None or absent: layer unchanged)."""
        self._frames_drawn += 1
        for name, (method, spread) in _LAYERS.items():
            value = layers.get(name)
            if value is None:
                continue
            show = getattr(self, method)
            if spread == "*" and not (name == "cloud" and isinstance(value, Mapping)):
                show(*value)
            elif spread == "**":
                show(**value)
            else:
                show(value)
