r"""Ray casting of a depth camera's pixels against scene primitives (vectorised numpy).

Every pixel k has the ray ``o + t·d_k`` with ``o = p_rd`` and ``d_k = R_rd (x_n, y_n, 1)``
(eq 23 with unit depth), so the first hit's ``t`` is the pixel's depth z_d. Each bounded
primitive is only tested against the pixels of the image rectangle that its bounding box
projects to, which keeps a 320×240 frame of a robot, a person and a room at a few
milliseconds.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..perception.camera import DepthCamera
from .labels import NONE
from .primitives import Primitive

__all__ = ["RayCast", "pixel_window", "raycast"]


class RayCast(NamedTuple):
    """The noiseless image of a scene.

    Attributes:
        depth: Depth z_d of the first hit, shape (H, W) [m]; ``inf`` where nothing is hit.
        labels: Label of the primitive hit, shape (H, W) uint8 (``NONE`` for no hit).
        primitive: Index of the primitive hit in the list given, shape (H, W); −1 for none.
        cos_incidence: |cos| of the angle between the ray and the surface normal, shape (H, W);
            0 where nothing is hit (grazing surfaces have small values).
    """

    depth: NDArray[np.float64]
    labels: NDArray[np.uint8]
    primitive: NDArray[np.int32]
    cos_incidence: NDArray[np.float64]


_CORNERS = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=bool)
"""The 8 corners of a box: True takes the upper bound of that axis."""


def pixel_window(
    camera: DepthCamera, lo: NDArray[np.float64], hi: NDArray[np.float64]
) -> tuple[int, int, int, int] | None:
    """Image rectangle ``(v0, v1, u0, u1)`` (half-open) that contains the box [lo, hi].

    ``None`` when the box is entirely behind the camera; the whole image when it straddles
    the camera plane (projection is not bounded there).
    """
    u, v, z = camera.image_coordinates(np.where(_CORNERS, hi, lo))
    if np.all(z <= 0):
        return None
    if np.any(z <= 1e-3):
        return 0, camera.height, 0, camera.width
    u0 = max(int(np.floor(u.min())), 0)
    u1 = min(int(np.ceil(u.max())) + 1, camera.width)
    v0 = max(int(np.floor(v.min())), 0)
    v1 = min(int(np.ceil(v.max())) + 1, camera.height)
    if u0 >= u1 or v0 >= v1:
        return None
    return v0, v1, u0, u1


def raycast(
    camera: DepthCamera, primitives: Sequence[Primitive], behind: RayCast | None = None
) -> RayCast:
    """First hit of every pixel's ray among ``primitives`` (the camera must be outside them).

    ``behind``: the image of further primitives, listed *after* ``primitives`` (an earlier
    ``raycast`` of them with this camera; a static environment is cast once). The result is
    the image of the whole list, bit for bit: a pixel takes the ``behind`` hit only where it
    is strictly nearer (ties go to the earlier primitive, as in one pass), with its
    primitive index shifted by ``len(primitives)``, its label and its incidence.
    """
    H, W = camera.shape
    rays = camera.rays_base.reshape(H, W, 3)
    dd_all = camera.ray_norms2.reshape(H, W)
    origin = camera.pose.translation.copy()
    depth = np.full((H, W), np.inf)
    prim = np.full((H, W), -1, dtype=np.int32)
    windows: list[tuple[int, int, int, int] | None] = []
    for k, p in enumerate(primitives):
        box = p.aabb()
        win = (0, H, 0, W) if box is None else pixel_window(camera, *box)
        windows.append(win)
        if win is None:
            continue
        v0, v1, u0, u1 = win
        d = rays[v0:v1, u0:u1].reshape(-1, 3)
        t = p.first_hit(origin, d, dd_all[v0:v1, u0:u1].reshape(-1)).reshape(v1 - v0, u1 - u0)
        sub = depth[v0:v1, u0:u1]
        closer = t < sub
        np.copyto(sub, t, where=closer)
        np.copyto(prim[v0:v1, u0:u1], k, where=closer)
    labels = np.full((H, W), NONE, dtype=np.uint8)
    cos = np.zeros((H, W))
    if behind is not None:
        far = behind.depth < depth
        np.copyto(depth, behind.depth, where=far)
        np.copyto(prim, behind.primitive + len(primitives), where=far)
        np.copyto(labels, behind.labels, where=far)
        np.copyto(cos, behind.cos_incidence, where=far)
    for k, (p, win) in enumerate(zip(primitives, windows, strict=True)):
        if win is None:
            continue
        v0, v1, u0, u1 = win
        mine = prim[v0:v1, u0:u1] == k
        if not mine.any():
            continue
        d = rays[v0:v1, u0:u1][mine]
        pts = origin + d * depth[v0:v1, u0:u1][mine][:, None]
        n = p.normals(pts)
        cos[v0:v1, u0:u1][mine] = np.abs(np.einsum("ij,ij->i", n, d)) / np.sqrt(
            dd_all[v0:v1, u0:u1][mine]
        )
        labels[v0:v1, u0:u1][mine] = p.label
    return RayCast(depth, labels, prim, cos)
