r"""What no camera sees: the unseen part of the range of influence (issue #13).

A depth camera measures the points of its view volume

    V = {p : near ≤ z_d ≤ far, −½ ≤ x_p ≤ W − ½, −½ ≤ y_p ≤ H − ½}

(p_d = R_rdᵀ (p − p_rd) = (x_d, y_d, z_d) in the camera frame, (x_p, y_p) its pixel by
eqs 23–24, inverted): a convex polytope (z_d ≥ near > 0 makes the pixel bounds linear). With
cameras V_1 … V_K the unseen space is U = ℝ³ ∖ ∪_k V_k. Anything in U — a person beside the
view, or nearer to a camera than its minimum range — yields no depth point, so with the
paper's perception U counts as free. Occlusions (the far side of a person, the space behind
the arm) are not part of U here: they are the shadows of :mod:`~hrica.perception.shadow`.

U is static in the base frame (the cameras are), so it is computed once per camera set:

* :class:`UnseenSpace` holds the cells of a grid (side ``resolution`` [m], octomap's keys
  k = ⌊p / res⌋) over the workspace ball padded by η_lim (no link reaches beyond it) that
  meet U: a cell is left out only when one camera's V contains all its 8 corners (then,
  V being convex, the whole cell box). The cells therefore cover U ∩ ball, and every
  distance to them is ≤ the distance to U (by at most the cell diagonal res·√3).
* :meth:`UnseenSpace.obstacles` is U as one :class:`~hrica.obstacles.Obstacle` (possibly
  human, velocity 0: the monitor assumes v_h for it): the cells on U's surface (a seen face
  neighbour), which hold the nearest cell of any link outside U, and every cell within the
  reach, where a link can be inside U and must then be in contact, not at the distance of
  U's surface (the interior beyond the reach changes no distance: 4–6× fewer cells, about
  half the query time of the solid set). With ``Perception(unseen="occupied")`` it joins
  every frame's obstacles, so the distances, dampers and the SSM cannot be optimistic about
  a person outside the view.
* :meth:`UnseenSpace.coverage` gives, at θ = q, the unseen fraction of the influence region
  I(q) = {p : 0 < c(p) ≤ η_lim} above the floor (c the distance to the nearest moving link
  capsule; sampled on a grid, each point tested exactly), the same within d_i, and each
  moving link's distance to the unseen cells.
"""

from __future__ import annotations

import copy
import math
import warnings
from collections.abc import Sequence
from functools import cached_property
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .._validation import positive
from ..exceptions import HricaWarning
from ..obstacles import Obstacle
from ..robots.robot import Robot
from ..state import RobotState
from .camera import DepthCamera
from .workspace import Workspace

__all__ = [
    "UNSEEN_OPTIONS",
    "Coverage",
    "UnseenCoverage",
    "UnseenSpace",
    "UnseenSpaceWarning",
    "seen_by",
]

#: Values of ``Perception(unseen=...)``: ``"free"`` (the paper's) or ``"occupied"``.
UNSEEN_OPTIONS = ("free", "occupied")


class UnseenSpaceWarning(HricaWarning):
    """Part of the space within d_i of the arm is seen by no camera (it counts as free)."""


def seen_by(cameras: Sequence[DepthCamera], points: NDArray[np.float64]) -> NDArray[np.bool_]:
    """True for the points (N, 3) [m] inside some camera's view volume V, shape (N,)."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    seen = np.zeros(len(pts), dtype=bool)
    for cam in cameras:
        u, v, z = cam.image_coordinates(pts)
        with np.errstate(invalid="ignore"):
            seen |= (
                (z >= cam.near) & (z <= cam.far) & (u >= -0.5) & (u <= cam.width - 0.5)
                & (v >= -0.5) & (v <= cam.height - 0.5)
            )  # fmt: skip
    return seen


class Coverage(NamedTuple):
    """What the cameras see of the influence region at θ = q.

    Attributes:
        unseen_fraction: Share of the influence region I(q) = {p : 0 < c(p) ≤ η_lim, above
            the floor cut} that no camera sees (c: the distance to the nearest moving link
            capsule).
        unseen_fraction_within_d_i: The same share of {p : 0 < c(p) ≤ d_i}.
        link_distance: Distance of each moving link capsule to the unseen cells, shape (L,)
            [m] (≤ its distance to U; 0 when it reaches into them).
        links: Names of those links (the robot's capsules on joints > 0).
    """

    unseen_fraction: float
    unseen_fraction_within_d_i: float
    link_distance: NDArray[np.float64]
    links: tuple[str, ...]

    @property
    def min_distance(self) -> float:
        """The smallest link distance to the unseen cells [m] (inf without moving links)."""
        return float(self.link_distance.min()) if len(self.link_distance) else math.inf


class UnseenSpace:
    """The unseen cells of a camera set around a robot (see the module docstring).

    Args:
        robot: The robot (its workspace ball and its moving link capsules).
        cameras: The depth cameras (intrinsics, pose T_rd, range [near, far]).
        eta_lim: η_lim [m]: the ball of the cells is the workspace ball padded by it.
        resolution: Cell side [m] (distances to the cells underestimate those to U by up to
            resolution·√3: the safe side).
        sample: Spacing [m] of the grid on which :meth:`coverage` samples the influence region.
    """

    def __init__(
        self,
        robot: Robot,
        cameras: Sequence[DepthCamera],
        eta_lim: float = 0.6,
        resolution: float = 0.04,
        sample: float = 0.05,
    ) -> None:
        self.robot = robot
        self.cameras = tuple(cameras)
        self.eta_lim = positive(eta_lim, "eta_lim")
        self.resolution = res = positive(resolution, "resolution")
        self.sample = positive(sample, "sample")
        ws = Workspace.of_robot(robot, padding=self.eta_lim)
        self.workspace = ws
        lo = np.floor((ws.centre - ws.radius) / res).astype(np.int64)
        hi = np.floor((ws.centre + ws.radius) / res).astype(np.int64)
        axes = [np.arange(lo[j], hi[j] + 2) * res for j in range(3)]  # the cells' corners
        corners = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
        n = tuple(len(a) - 1 for a in axes)
        covered = np.zeros(n, dtype=bool)  # some camera's V holds all 8 corners
        for cam in self.cameras:
            c = seen_by((cam,), corners.reshape(-1, 3)).reshape(corners.shape[:3])
            covered |= (
                c[:-1, :-1, :-1] & c[1:, :-1, :-1] & c[:-1, 1:, :-1] & c[:-1, :-1, 1:]
                & c[1:, 1:, :-1] & c[1:, :-1, 1:] & c[:-1, 1:, 1:] & c[1:, 1:, 1:]
            )  # fmt: skip
        centres = corners[:-1, :-1, :-1] + 0.5 * res
        d2 = ((centres - ws.centre) ** 2).sum(axis=-1)
        hd = 0.5 * math.sqrt(3.0) * res
        in_ball = (d2 <= (ws.radius + hd) ** 2) & (centres[..., 2] + 0.5 * res >= ws.floor_z)
        unseen = in_ball & ~covered
        seen = np.pad(covered, 1)  # beyond the grid: no link within η_lim, count it unseen
        seen[0, :, :] = seen[-1, :, :] = seen[:, 0, :] = seen[:, -1, :] = False
        seen[:, :, 0] = seen[:, :, -1] = False
        face = (
            seen[:-2, 1:-1, 1:-1] | seen[2:, 1:-1, 1:-1] | seen[1:-1, :-2, 1:-1]
            | seen[1:-1, 2:, 1:-1] | seen[1:-1, 1:-1, :-2] | seen[1:-1, 1:-1, 2:]
        )  # fmt: skip
        #: Centres of the cells that meet U inside the ball, shape (M, 3) [m].
        self.cells: NDArray[np.float64] = np.ascontiguousarray(centres[unseen])
        # the obstacle's cells: U's surface (the nearest cells of a link outside U) and, in
        # the reach (where a link can be inside U: then in contact), all of them
        reach = ws.radius - self.eta_lim + hd
        kept = unseen & (face | (d2 <= reach * reach))
        #: The cells of the obstacle: those of :attr:`cells` on U's surface (a seen
        #: face-neighbour) or within the robot's reach, shape (M_o, 3) [m].
        self.obstacle_cells: NDArray[np.float64] = np.ascontiguousarray(centres[kept])
        self._obstacles: list[Obstacle] | None = None

    @cached_property
    def _tree(self):
        from scipy.spatial import cKDTree

        return cKDTree(self.cells)

    def obstacles(self, stamp: float = 0.0) -> list[Obstacle]:
        """U as obstacles (possibly human, velocity 0) stamped ``stamp`` [s]; empty when
        every cell is seen. One camera: :meth:`half_spaces` (exact); several: the cells of
        :attr:`obstacle_cells` as one octree. Built once; each call gives shallow copies (the
        geometry and the octree's cell grid are shared)."""
        if not len(self.cells):
            return []
        if self._obstacles is None:
            cells = self.obstacle_cells
            self._obstacles = (
                self.half_spaces() if len(self.cameras) == 1
                else [Obstacle.from_points(cells, self.resolution, label="unseen", human=True)]
            )  # fmt: skip
        out = [copy.copy(o) for o in self._obstacles]
        for o in out:
            o.stamp = float(stamp)
        return out

    def half_spaces(self) -> list[Obstacle]:
        """One camera's U = ∪_i {p : n_i · p > b_i}, the outside of each face of V (near,
        far, the four image edges), within the ball (centre c, radius R): per face that
        meets the ball a ``coal.Box`` 2R × 2R (× 2R deep, or to the ball's far side) with
        one face on the plane, centred over c's projection. Inside the ball it holds H_i's
        points, and a point p of V ∩ ball is as far from it as from the plane (the foot of
        p is within R of c's projection), so the distances are exact; a link in U is in
        contact. Boxes are measured in closed form (:mod:`~hrica.avoidance.primitive_pairs`):
        ≈ 10× cheaper than the cells.
        """
        import coal
        import pinocchio as pin

        cam, ws = self.cameras[0], self.workspace
        R, c = ws.radius, ws.centre
        left, right = (-0.5 - cam.cx) / cam.fx, (cam.width - 0.5 - cam.cx) / cam.fx
        top, bottom = (-0.5 - cam.cy) / cam.fy, (cam.height - 0.5 - cam.cy) / cam.fy
        faces = [((0, 0, -1), -cam.near), ((0, 0, 1), cam.far), ((-1, 0, left), 0.0),
                 ((1, 0, -right), 0.0), ((0, -1, top), 0.0), ((0, 1, -bottom), 0.0)]  # fmt: skip
        out = []
        for n_d, b_d in faces:  # V: n_d · p_d ≤ b_d in the camera frame
            k = float(np.linalg.norm(n_d))
            n = cam.pose.rotation @ (np.array(n_d) / k)
            b = b_d / k + float(n @ cam.pose.translation)
            s = float(n @ c) - b  # c's signed distance outside the face
            if s < -R:
                continue  # the ball is inside this face's half-space of V
            e1 = np.cross(n, (1.0, 0.0, 0.0) if abs(n[0]) < 0.9 else (0.0, 1.0, 0.0))
            e1 /= np.linalg.norm(e1)
            depth = max(2 * R, s + R)  # s > R: the whole ball is outside the face
            M = pin.SE3(np.column_stack([e1, np.cross(n, e1), n]), c - (s - 0.5 * depth) * n)
            box = coal.Box(2 * R, 2 * R, depth)
            out.append(Obstacle.from_shape(box, M, label="unseen", human=True))
        return out

    def link_distances(self, q: NDArray[np.float64]) -> tuple[NDArray[np.float64], tuple]:
        """Distance of each moving link capsule at θ = q to the unseen cells (boxes), shape
        (L,) [m], and the links' names: the axis sampled every resolution/2, the nearest cell
        centre minus the half-diagonal and the capsule radius, clipped at 0 (within res/4 of
        the exact capsule–cell distance, below it by up to the half-diagonal)."""
        caps = self._capsules(q)
        names = tuple(c.name for c in caps)
        if not caps or not len(self.cells):
            return np.full(len(caps), math.inf), names
        hd = 0.5 * math.sqrt(3.0) * self.resolution
        m = [max(2, int(np.linalg.norm(c.b - c.a) / (0.5 * self.resolution)) + 2) for c in caps]
        axis = np.concatenate(
            [
                c.a + np.linspace(0.0, 1.0, k)[:, None] * (c.b - c.a)
                for c, k in zip(caps, m, strict=True)
            ]
        )
        d = self._tree.query(axis)[0]  # one query for every link's axis samples
        nearest = np.minimum.reduceat(d, np.cumsum([0, *m[:-1]]))
        return np.maximum(0.0, nearest - hd - np.array([c.radius for c in caps])), names

    def coverage(self, q: NDArray[np.float64], d_i: float = 0.4) -> Coverage:
        """The :class:`Coverage` of the robot at θ = q (d_i [m]: the dampers' influence)."""
        caps = self._capsules(q)
        dist, names = self.link_distances(q)
        if not caps:
            return Coverage(0.0, 0.0, dist, names)
        a = np.array([c.a for c in caps])
        b = np.array([c.b for c in caps])
        r = np.array([c.radius for c in caps])
        lo = np.minimum(a, b).min(axis=0) - r.max() - self.eta_lim
        hi = np.maximum(a, b).max(axis=0) + r.max() + self.eta_lim
        h = self.sample
        axes = [np.arange(lo[j] + 0.5 * h, hi[j], h) for j in range(3)]
        pts = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        c = np.full(len(pts), np.inf)  # c(p): the distance to the nearest capsule
        for ak, bk, rk in zip(a, b, r, strict=True):
            ab = bk - ak
            t = np.clip((pts - ak) @ ab / max(float(ab @ ab), 1e-18), 0.0, 1.0)
            np.minimum(c, np.linalg.norm(pts - ak - t[:, None] * ab, axis=1) - rk, out=c)
        unseen = ~seen_by(self.cameras, pts)
        above = (c > 0.0) & (pts[:, 2] >= self.workspace.floor_z)  # the floor: no one there
        region = above & (c <= self.eta_lim)
        near = above & (c <= d_i)
        frac = float(unseen[region].mean()) if region.any() else 0.0
        frac_i = float(unseen[near].mean()) if near.any() else 0.0
        return Coverage(frac, frac_i, dist, names)

    def warn_if_unseen(self, q: NDArray[np.float64], d_i: float = 0.4) -> Coverage:
        """:meth:`coverage` at q, with an :class:`UnseenSpaceWarning` when part of the space
        within d_i of the arm is unseen."""
        cov = self.coverage(q, d_i)
        if cov.unseen_fraction_within_d_i > 0.0:
            warnings.warn(
                f"{100 * cov.unseen_fraction_within_d_i:.2g} % of the space within d_i = "
                f"{d_i:g} m of the arm ({100 * cov.unseen_fraction:.2g} % of the range of "
                f"influence η_lim = {self.eta_lim:g} m) is seen by no camera; nearest unseen "
                f"space {cov.min_distance:.3f} m from a link. It counts as free unless "
                "Perception(unseen='occupied') (hrica: --unseen occupied)",
                UnseenSpaceWarning,
                stacklevel=3,
            )
        return cov

    @cached_property
    def _state(self) -> RobotState:
        return RobotState(self.robot)

    def _capsules(self, q):
        self._state.update(np.asarray(q, dtype=np.float64))
        return [c for c in self._state.capsules() if c.joint > 0]


class UnseenCoverage:
    """The coverage of a run of ``perception`` (a :class:`~hrica.perception.Perception`): at
    θ(0) = ``q0`` at start-up (:meth:`UnseenSpace.warn_if_unseen`), then θ at every frame
    (:meth:`record`) for the run's :meth:`metrics`."""

    def __init__(self, perception, q0: NDArray[np.float64], d_i: float = 0.4) -> None:
        self.space: UnseenSpace = perception.unseen_space
        self.start = self.space.warn_if_unseen(q0, d_i)
        self.q: list[NDArray[np.float64]] = []

    def record(self, q: NDArray[np.float64]) -> None:
        """Note θ = q of a frame."""
        self.q.append(np.array(q, dtype=np.float64))

    def metrics(self) -> dict[str, float]:
        """``unseen_influence_fraction`` (at the start) and ``unseen_min_distance_m`` (the
        smallest link distance to the unseen cells at the start and over the frames)."""
        d = [self.start.min_distance]
        d += [float(self.space.link_distances(q)[0].min(initial=math.inf)) for q in self.q]
        return {"unseen_influence_fraction": self.start.unseen_fraction,
                "unseen_min_distance_m": min(d)}  # fmt: skip
