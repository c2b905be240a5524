r"""Triangle meshes and line segments of the view, built with numpy in the world frame.

Everything dynamic (arrows, capsules, spheres) is built as one triangle mesh per layer, so
that a live update of a layer is *one* MeshCat message whatever the number of arrows.
Surfaces of revolution are revolved about their local +z axis, then placed with a rotation
whose third column is the wanted axis.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "TriangleMesh",
    "arrow_mesh",
    "axis_frames",
    "capsule_mesh",
    "frustum_segments",
    "merge_meshes",
    "sphere_mesh",
]


class TriangleMesh(NamedTuple):
    """A triangle mesh with one colour per vertex.

    Attributes:
        vertices: Vertex positions, shape (V, 3) [m].
        faces: Vertex indices of the triangles, shape (F, 3), counter-clockwise seen from outside.
        colours: RGB per vertex in [0, 1], shape (V, 3).
    """

    vertices: NDArray[np.float64]
    faces: NDArray[np.int64]
    colours: NDArray[np.float64]


_EMPTY = TriangleMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros((0, 3)))


def axis_frames(directions: ArrayLike) -> NDArray[np.float64]:
    """Rotations R with R e_z = d/‖d‖ for each direction d, shape (K, 3, 3).

    The first column is the normalised cross product of d with the world axis least aligned
    with it, so the frame is well defined for every non-zero d.
    """
    d = np.atleast_2d(np.asarray(directions, dtype=float))
    z = d / np.linalg.norm(d, axis=1, keepdims=True)
    helper = np.eye(3)[np.argmin(np.abs(z), axis=1)]
    x = np.cross(helper, z)
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=2)


def _revolve(profile: NDArray[np.float64], sides: int) -> tuple[NDArray, NDArray]:
    """Surface of revolution of a (radius, z) profile about +z: (vertices (P·s, 3), faces)."""
    phi = np.linspace(0.0, 2 * np.pi, sides, endpoint=False)
    r, z = profile[:, 0:1], profile[:, 1:2]
    verts = np.stack(
        [r * np.cos(phi), r * np.sin(phi), np.broadcast_to(z, (len(profile), sides))], -1
    ).reshape(-1, 3)
    i = np.arange(len(profile) - 1)[:, None]
    j = np.arange(sides)[None, :]
    a = i * sides + j
    b = i * sides + (j + 1) % sides
    c = a + sides
    d = b + sides
    faces = np.concatenate([np.stack([a, b, d], -1), np.stack([a, d, c], -1)]).reshape(-1, 3)
    return verts, faces


def _place(
    template: tuple[NDArray, NDArray], rotation: NDArray, origin: NDArray, rgb: ArrayLike
) -> TriangleMesh:
    verts, faces = template
    v = verts @ rotation.T + origin
    return TriangleMesh(v, faces.astype(np.int64), np.tile(np.asarray(rgb, float)[:3], (len(v), 1)))


def merge_meshes(meshes: list[TriangleMesh]) -> TriangleMesh:
    """One mesh holding all ``meshes`` (face indices shifted)."""
    if not meshes:
        return _EMPTY
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return TriangleMesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.faces + o for m, o in zip(meshes, offsets, strict=True)]),
        np.concatenate([m.colours for m in meshes]),
    )


def arrow_mesh(
    origins: ArrayLike,
    vectors: ArrayLike,
    colours: ArrayLike,
    *,
    shaft_radius: float = 0.008,
    head_radius: float = 0.02,
    head_length: float = 0.05,
    sides: int = 12,
) -> TriangleMesh:
    """Arrows from ``origins`` to ``origins + vectors``: a cylinder shaft plus a cone head.

    An arrow shorter than ``head_length`` is all head, scaled to its length; a zero vector
    draws nothing.

    Args:
        origins: Tails, shape (K, 3) [m].
        vectors: Arrow vectors, shape (K, 3) [m]; the length is the drawn length.
        colours: RGB per arrow, shape (K, 3), or one RGB for all.
    """
    o = np.atleast_2d(np.asarray(origins, dtype=float))
    v = np.atleast_2d(np.asarray(vectors, dtype=float))
    rgb = np.broadcast_to(np.asarray(colours, dtype=float), (len(o), 3))
    length = np.linalg.norm(v, axis=1)
    keep = length > 1e-9
    if not keep.any():
        return _EMPTY
    frames = axis_frames(v[keep])
    out = []
    for rot, org, ell, c in zip(frames, o[keep], length[keep], rgb[keep], strict=True):
        h = min(head_length, ell)
        s = h / head_length
        z0 = ell - h
        profile = np.array(
            [[0, 0], [shaft_radius * s, 0], [shaft_radius * s, z0], [head_radius * s, z0], [0, ell]]
        )
        out.append(_place(_revolve(profile, sides), rot, org, c))
    return merge_meshes(out)


def _capsule_profile(radius: float, length: float, rings: int) -> NDArray[np.float64]:
    lat = np.linspace(-np.pi / 2, 0.0, rings)
    south = np.stack([radius * np.cos(lat), radius * np.sin(lat)], -1)
    north = np.stack([radius * np.cos(-lat[::-1]), -radius * np.sin(lat[::-1]) + length], -1)
    return np.concatenate([south, north])


def capsule_mesh(
    a: ArrayLike,
    b: ArrayLike,
    radius: float,
    colour: ArrayLike,
    *,
    sides: int = 16,
    rings: int = 6,
) -> TriangleMesh:
    """The capsule of points within ``radius`` [m] of segment ``a``–``b`` (shape (3,) each) [m].

    A zero-length segment gives a sphere.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    ab = b - a
    ell = float(np.linalg.norm(ab))
    rot = axis_frames(ab)[0] if ell > 1e-9 else np.eye(3)
    return _place(_revolve(_capsule_profile(radius, ell, rings), sides), rot, a, colour)


def sphere_mesh(
    centres: ArrayLike, radius: ArrayLike, colour: ArrayLike, *, sides: int = 16, rings: int = 6
) -> TriangleMesh:
    """Spheres of ``radius`` (scalar or shape (S,)) [m] at ``centres`` (S, 3) [m], as one mesh."""
    c = np.atleast_2d(np.asarray(centres, dtype=float))
    r = np.broadcast_to(np.asarray(radius, dtype=float), (len(c),))
    return merge_meshes([capsule_mesh(ci, ci, float(ri), colour, sides=sides, rings=rings)
                         for ci, ri in zip(c, r, strict=True)])  # fmt: skip


def frustum_segments(
    pose: pin.SE3,
    fx: float,
    fy: float,
    width: int,
    height: int,
    depth: float,
    *,
    cx: float | None = None,
    cy: float | None = None,
) -> NDArray[np.float64]:
    r"""Line segments of a pinhole camera's viewing frustum, shape (16, 3) [m] (8 segments).

    The camera's optical frame has z along the optical axis, x to the right and y down in the
    image (the usual depth-camera convention); ``pose`` maps it to the world. With the
    principal point (c_x, c_y) the far corners at depth ``depth`` are
    ``((u − c_x)·z/f_x, (v − c_y)·z/f_y, z)`` for u ∈ {0, w}, v ∈ {0, h} (the inverse of the
    projection u = f_x x/z + c_x, v = f_y y/z + c_y). Segments: the apex to each corner, then
    the far rectangle.

    Args:
        pose: Camera optical frame in the world.
        fx: Focal length f_x [px].
        fy: Focal length f_y [px].
        width: Image width [px].
        height: Image height [px].
        depth: Range drawn along the optical axis [m].
        cx: Principal point column c_x [px] (``None``: the image centre w/2).
        cy: Principal point row c_y [px] (``None``: the image centre h/2).
    """
    z = float(depth)
    cx = width / 2 if cx is None else float(cx)
    cy = height / 2 if cy is None else float(cy)
    corners = np.array(
        [[(u - cx) * z / fx, (v - cy) * z / fy, z]
         for u, v in ((0, 0), (width, 0), (width, height), (0, height))]
    )  # fmt: skip
    world = corners @ pose.rotation.T + pose.translation
    apex = pose.translation
    segs = []
    for k in range(4):
        segs += [apex, world[k]]
    for k in range(4):
        segs += [world[k], world[(k + 1) % 4]]
    return np.array(segs)
