r"""Recording a run as a MeshCat animation in one standalone HTML file that plays offline.

MeshCat animations (``meshcat.animation.Animation``) only animate *properties* of existing
objects (position, quaternion, scale, visibility, material colour), not geometry. So a
recording is built from a fixed set of objects:

- the robot's visuals, posed per frame;
- one arrow per link slot (a unit cylinder shaft and a unit cone head, scaled per frame; an
  unused slot is scaled to nothing). Its colour is the distance ramp quantised to 9 steps:
  each step is its own pre-coloured copy and the animation switches their visibility;
- the end-effector f_r arrow likewise;
- point-cloud *keyframes*: every ``cloud_every``-th cloud, subsampled to ``max_cloud_points``
  points, each its own object visible only until the next keyframe;
- human capsules (cylinder + two spheres per capsule slot), posed and scaled per frame.

The file is ``vis.static_html()`` of a private MeshCat server started for the export: about
1 MB of viewer JavaScript plus the scene (see :attr:`RecordingInfo.size`).
"""

from __future__ import annotations

import contextlib
import io
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import meshcat
import meshcat.geometry as mg
import numpy as np
import pinocchio as pin
from meshcat.animation import Animation
from numpy.typing import ArrayLike, NDArray

from .._validation import as_vector, positive, positive_int
from ..exceptions import InvalidParameterError
from ..robots.robot import Robot
from .cloud_layers import CLOUD_LAYERS, split_cloud
from .colours import (
    EE_REPULSION_COLOUR,
    LAYER_COLOURS,
    cluster_colours,
    distance_colour,
    hex_colour,
)
from .server import MeshcatServer
from .shapes import axis_frames

__all__ = ["Recorder", "RecordingInfo"]

_HIDDEN = [1e-6, 1e-6, 1e-6]
_SHAFT_R = 0.008
_HEAD_R = 0.02
_HEAD_L = 0.05
#: Link-arrow colours are quantised to this many steps of η/η_lim (plus one for η ≥ η_lim):
#: MeshCat animates visibility reliably, but a material-colour track binds to the object that
#: exists when the animation loads, which in a saved page is before the meshes arrive.
_BINS = 8


def _cone() -> mg.Cylinder:
    """Unit cone along +y (base radius 1, height 1), scaled per frame."""
    return mg.Cylinder(1.0, radiusTop=0.0, radiusBottom=1.0)


class RecordingInfo(NamedTuple):
    """What :meth:`Recorder.save_html` wrote.

    Attributes:
        path: The HTML file.
        size: Its size [bytes].
        frames: Number of animation frames.
        clouds: Number of point-cloud keyframes stored.
        cloud_points: Total cloud points stored over all keyframes.
    """

    path: Path
    size: int
    frames: int
    clouds: int
    cloud_points: int


@dataclass
class _Frame:
    visuals: list[NDArray[np.float64]]
    arrows: NDArray[np.float64]  # (K, 7): origin, vector, η/η_lim clipped to [0, 1]
    ee: NDArray[np.float64] | None  # (6,): origin, vector
    humans: list[tuple[NDArray, NDArray, float]] | None
    cloud: int | None = None  # index of the cloud keyframe shown from this frame on


def _y_to(direction: NDArray) -> NDArray:
    """Rotation taking MeshCat's cylinder axis +y to ``direction``."""
    r = axis_frames(direction)[0]  # columns x, y, z with z = direction
    return np.stack([r[:, 0], r[:, 2], -r[:, 1]], axis=1)  # y -> direction, right-handed


def _placed(node: Any, rotation: NDArray, position: NDArray, scale: list[float]) -> None:
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rotation, position
    node.set_transform(t)
    node.set_property("scale", "vector3", scale)


def load_visuals(vis: meshcat.Visualizer, robot: Robot, colour: Any = None) -> list[str]:
    """Load the robot's visuals under ``robot/`` of ``vis`` (``colour``: RGBA overriding
    theirs); return their MeshCat paths (relative to ``/meshcat``)."""
    from pinocchio.visualize import MeshcatVisualizer

    viz = MeshcatVisualizer(robot.model, None, robot.visual_model)
    viz.initViewer(viewer=vis, loadModel=False)
    viz.loadViewerModel(rootNodeName="robot", visual_color=colour)
    vt = pin.GeometryType.VISUAL
    return [viz.getViewerNodeName(go, vt) for go in robot.visual_model.geometryObjects]


class Recorder:
    """Collect frames of a run and save them as a standalone animated HTML page.

    Args:
        robot: The robot drawn.
        fps: Playback rate [frames/s] (the rate frames were taken at, e.g. the view's rate).
        max_cloud_points: Points kept per cloud keyframe (evenly subsampled).
        cloud_every: Keep one cloud in this many frames.
        arrow_scale: Drawn length of a link arrow per unit of magnitude [m] (as LiveView).
        ee_scale: Drawn length of the f_r arrow per m/s [m/(m/s)].
        point_size: Drawn size of a cloud point [m].
    """

    def __init__(
        self,
        robot: Robot,
        *,
        fps: float = 30.0,
        max_cloud_points: int = 2000,
        cloud_every: int = 10,
        arrow_scale: float = 0.3,
        ee_scale: float = 1.0,
        point_size: float = 0.012,
    ) -> None:
        self.robot = robot
        self.fps = positive(fps, "fps")
        self.max_cloud_points = positive_int(max_cloud_points, "max_cloud_points")
        self.cloud_every = positive_int(cloud_every, "cloud_every")
        self.arrow_scale = positive(arrow_scale, "arrow_scale")
        self.ee_scale = positive(ee_scale, "ee_scale")
        self.point_size = positive(point_size, "point_size")
        self._data = robot.model.createData()
        self._gdata = pin.GeometryData(robot.visual_model)
        self._frames: list[_Frame] = []
        self._clouds: list[tuple[NDArray[np.float32], NDArray[np.float32]]] = []
        self._last_q = robot.q_home.copy()

    def __len__(self) -> int:
        return len(self._frames)

    def add_frame(
        self,
        q: ArrayLike | None = None,
        *,
        cloud: Any = None,
        link_repulsion: dict[str, Any] | None = None,
        ee_repulsion: tuple[ArrayLike, ArrayLike] | None = None,
        humans: Any = None,
    ) -> None:
        """Append one frame; arguments as for :meth:`hrica.viz.LiveView.update`.

        ``q`` None repeats the last pose; a missing layer is not drawn in this frame.
        """
        if q is not None:
            self._last_q = as_vector(q, self.robot.nq, "q").copy()
        pin.forwardKinematics(self.robot.model, self._data, self._last_q)
        pin.updateGeometryPlacements(
            self.robot.model, self._data, self.robot.visual_model, self._gdata
        )
        visuals = [m.homogeneous.copy() for m in self._gdata.oMg]
        arrows = np.zeros((0, 9))
        if link_repulsion is not None:
            arrows = self._arrows(**link_repulsion)
        ee = None
        if ee_repulsion is not None:
            p = as_vector(ee_repulsion[0], 3, "position", InvalidParameterError)
            f = as_vector(ee_repulsion[1], 3, "f_r", InvalidParameterError)
            ee = np.concatenate([p, f * self.ee_scale])
        caps = None
        if humans is not None:
            caps = [
                (np.asarray(c.a, float), np.asarray(c.b, float), float(c.radius))
                if hasattr(c, "radius")
                else (np.asarray(c[0], float), np.asarray(c[1], float), float(c[2]))
                for c in humans
            ]
        frame = _Frame(visuals, arrows, ee, caps)
        if cloud is not None and len(self._frames) % self.cloud_every == 0:
            frame.cloud = self._store_cloud(cloud)
        self._frames.append(frame)

    def _arrows(
        self,
        witness_link: ArrayLike,
        witness_obstacle: ArrayLike,
        directions: ArrayLike,
        magnitudes: ArrayLike,
        distances: ArrayLike,
        eta_lim: float,
    ) -> NDArray[np.float64]:
        del witness_obstacle  # segments are not animated (lines cannot be re-shaped)
        dist = np.atleast_1d(np.asarray(distances, dtype=float))
        keep = np.isfinite(dist) & (np.asarray(magnitudes, dtype=float) > 0)
        p = np.asarray(witness_link, dtype=float).reshape(-1, 3)[keep]
        d = np.asarray(directions, dtype=float).reshape(-1, 3)[keep]
        m = np.asarray(magnitudes, dtype=float)[keep]
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(d)) and np.all(np.isfinite(m))):
            raise InvalidParameterError("link repulsion has non-finite entries on a finite row")
        norm = np.linalg.norm(d, axis=1)
        if (norm == 0).any():
            raise InvalidParameterError("a link with a non-zero magnitude has a zero direction")
        vec = d / norm[:, None] * (self.arrow_scale * m)[:, None]
        eta_lim = positive(eta_lim, "eta_lim")
        t = np.clip(dist[keep] / eta_lim, 0.0, 1.0)
        return np.hstack([p, vec, t[:, None]])

    def _store_cloud(self, cloud: Any) -> int:
        layers = split_cloud(cloud) if isinstance(cloud, Mapping) else split_cloud(*cloud)
        pts, rgb = [], []
        for name in CLOUD_LAYERS:
            p, ids = layers[name]
            pts.append(p)
            rgb.append(
                cluster_colours(ids)
                if name == "obstacle"
                else np.tile(LAYER_COLOURS[name], (len(p), 1))
            )
        allp, allc = np.concatenate(pts), np.concatenate(rgb)
        if len(allp) > self.max_cloud_points:
            idx = np.linspace(0, len(allp) - 1, self.max_cloud_points).astype(np.int64)
            allp, allc = allp[idx], allc[idx]
        self._clouds.append((allp.astype(np.float32), allc.astype(np.float32)))
        return len(self._clouds) - 1

    # ------------------------------------------------------------------ export
    def save_html(self, path: str | os.PathLike[str]) -> RecordingInfo:
        """Write the recording as a standalone HTML page that plays in any browser offline.

        Raises:
            InvalidParameterError: No frame was recorded.
            ViewerError: The private MeshCat server could not be started.
        """
        if not self._frames:
            raise InvalidParameterError("nothing recorded: add frames before save_html")
        out = Path(path)
        with MeshcatServer() as server:
            with contextlib.redirect_stdout(io.StringIO()):
                vis = meshcat.Visualizer(zmq_url=server.zmq_url)
            try:
                html = self._build(vis)
            finally:
                vis.window.zmq_socket.close(linger=0)
        out.write_text(html, encoding="utf-8")
        return RecordingInfo(
            out, out.stat().st_size, len(self._frames), len(self._clouds),
            sum(len(p) for p, _ in self._clouds),
        )  # fmt: skip

    def _build(self, vis: meshcat.Visualizer) -> str:
        names = load_visuals(vis, self.robot)
        scales = [np.asarray(go.meshScale, float) for go in self.robot.visual_model.geometryObjects]
        n_arrows = max(len(f.arrows) for f in self._frames)
        bins = distance_colour(np.arange(_BINS + 1) / _BINS, 1.0)  # colour of each bin's low edge
        for k in range(n_arrows):
            for j, rgb in enumerate(bins):
                material = mg.MeshBasicMaterial(color=hex_colour(rgb))
                vis[f"repulsion/links/{k}/shaft/{j}"].set_object(
                    mg.Cylinder(1.0, _SHAFT_R), material
                )
                vis[f"repulsion/links/{k}/head/{j}"].set_object(_cone(), material)
        has_ee = any(f.ee is not None for f in self._frames)
        if has_ee:
            magenta = mg.MeshBasicMaterial(color=hex_colour(EE_REPULSION_COLOUR))
            vis["repulsion/ee/shaft/0"].set_object(mg.Cylinder(1.0, 0.01), magenta)
            vis["repulsion/ee/head/0"].set_object(_cone(), magenta)
        n_humans = max((len(f.humans) for f in self._frames if f.humans), default=0)
        skin = mg.MeshLambertMaterial(color=0xF5C29E)
        for k in range(n_humans):
            vis[f"humans/{k}/body"].set_object(mg.Cylinder(1.0, 1.0), skin)
            vis[f"humans/{k}/a"].set_object(mg.Sphere(1.0), skin)
            vis[f"humans/{k}/b"].set_object(mg.Sphere(1.0), skin)
        for k, (pts, rgb) in enumerate(self._clouds):
            vis[f"cloud/{k}"].set_object(
                mg.Points(mg.PointsGeometry(pts.T, rgb.T), mg.PointsMaterial(size=self.point_size))
            )
        anim = Animation(default_framerate=self.fps)
        shown_bin: dict[int, int | None] = {}
        for i, fr in enumerate(self._frames):
            with anim.at_frame(vis, i) as f:
                for name, t, s in zip(names, fr.visuals, scales, strict=True):
                    f[name].set_transform(t)
                    if not np.allclose(s, 1.0):
                        f[name].set_property("scale", "vector3", list(map(float, s)))
                for k in range(n_arrows):
                    arrow = fr.arrows[k] if k < len(fr.arrows) else None
                    self._arrow_frame(f, f"repulsion/links/{k}", arrow)
                    j = None if arrow is None else min(int(arrow[6] * _BINS), _BINS)
                    if i == 0 or j != shown_bin.get(k):  # boolean keys only where they change
                        for b in range(_BINS + 1):
                            for part in ("shaft", "head"):
                                f[f"repulsion/links/{k}/{part}/{b}"].set_property(
                                    "visible", "boolean", b == j
                                )
                        shown_bin[k] = j
                if has_ee:
                    self._arrow_frame(f, "repulsion/ee", fr.ee)
                for k in range(n_humans):
                    cap = fr.humans[k] if fr.humans and k < len(fr.humans) else None
                    self._capsule_frame(f, f"humans/{k}", cap)
                if fr.cloud is not None or i == 0:
                    for k in range(len(self._clouds)):
                        f[f"cloud/{k}"].set_property("visible", "boolean", k == fr.cloud)
        vis.set_animation(anim, play=True, repetitions=1)
        return str(vis.static_html())

    @staticmethod
    def _arrow_frame(f: Any, path: str, arrow: NDArray | None) -> None:
        shaft, head = f[f"{path}/shaft"], f[f"{path}/head"]
        if arrow is None or np.linalg.norm(arrow[3:6]) < 1e-9:
            for node in (shaft, head):
                _placed(node, np.eye(3), np.zeros(3), _HIDDEN)
            return
        o, v = arrow[:3], arrow[3:6]
        ell = float(np.linalg.norm(v))
        u = v / ell
        h = min(_HEAD_L, ell)
        s = h / _HEAD_L
        rot = _y_to(u)
        _placed(shaft, rot, o + u * (ell - h) / 2, [s, max(ell - h, 1e-6), s])
        _placed(head, rot, o + u * (ell - h / 2), [_HEAD_R * s, h, _HEAD_R * s])

    @staticmethod
    def _capsule_frame(f: Any, path: str, cap: tuple[NDArray, NDArray, float] | None) -> None:
        nodes = [f[f"{path}/body"], f[f"{path}/a"], f[f"{path}/b"]]
        if cap is None:
            for node in nodes:
                _placed(node, np.eye(3), np.zeros(3), _HIDDEN)
            return
        a, b, r = cap
        ab = b - a
        ell = float(np.linalg.norm(ab))
        rot = _y_to(ab) if ell > 1e-9 else np.eye(3)
        _placed(nodes[0], rot, 0.5 * (a + b), [r, max(ell, 1e-6), r])
        for node, c in ((nodes[1], a), (nodes[2], b)):
            _placed(node, np.eye(3), c, [r, r, r])
