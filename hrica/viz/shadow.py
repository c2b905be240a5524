r"""The shadow volume in the live view: the space the cameras cannot see, drawn as a surface.

With occlusion on, :attr:`PerceptionResult.shadow <hrica.perception.PerceptionResult>` holds
the centres of the occupied shadow cells (cubes [k·res, (k + 1)·res]³,
:mod:`hrica.perception.shadow`). :func:`shadow_mesh` turns them into the surface of their
union: one square (two triangles) for every face between an occupied and a free cell, so a
shadow of M cells costs O(surface), not 12·M triangles, and the drawn volume is exactly the
occupied one (the surface is closed and oriented outwards: by the divergence theorem it
encloses M·res³). :meth:`LiveView.show_shadow <hrica.viz.LiveView.show_shadow>` draws it as
the ``shadow`` layer.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from .._validation import positive
from ..exceptions import InvalidParameterError
from .shapes import TriangleMesh

__all__ = ["SHADOW_COLOUR", "shadow_mesh"]

#: RGB of the shadow surface.
SHADOW_COLOUR = (0.45, 0.30, 0.75)

#: Per face direction: the axis, the side (0: lower face, 1: upper) and the two in-plane axes
#: in the order that makes the corners counter-clockwise seen from outside.
_FACES = ((0, 1, 1, 2), (0, 0, 2, 1), (1, 1, 2, 0), (1, 0, 0, 2), (2, 1, 0, 1), (2, 0, 1, 0))
_SQUARE = np.array([[0, 0], [1, 0], [1, 1], [0, 1]])


def shadow_mesh(
    centres: ArrayLike, resolution: float, colour: ArrayLike = SHADOW_COLOUR
) -> TriangleMesh:
    """The closed surface of the union of the cells holding ``centres`` (N, 3) [m].

    Args:
        centres: Points, one or more per occupied cell (cell k = ⌊x / res⌋), shape (N, 3) [m].
        resolution: Cell side res [m] (> 0), the octree's.
        colour: RGB in [0, 1] of every vertex.

    Returns:
        Triangles counter-clockwise seen from outside, two per exposed cell face.

    Raises:
        InvalidParameterError: not an (N, 3) finite array, a bad resolution or colour.
    """
    res = positive(resolution, "resolution")
    x = np.asarray(centres, dtype=np.float64)
    if x.ndim != 2 or x.shape[1] != 3 or not np.isfinite(x).all():
        raise InvalidParameterError(
            f"centres must be a finite (N, 3) array [m], got shape {np.shape(centres)}"
        )
    rgb = np.asarray(colour, dtype=np.float64)
    if rgb.shape != (3,) or not ((rgb >= 0) & (rgb <= 1)).all():
        raise InvalidParameterError(f"colour must be RGB in [0, 1], got {colour!r}")
    if not len(x):
        return TriangleMesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros((0, 3)))
    cells = np.floor(x / res).astype(np.int64)
    lo = np.array([cells[:, j].min() for j in range(3)]) - 1
    rel = cells - lo
    span = np.array([rel[:, j].max() for j in range(3)]) + 2
    grid = np.zeros(tuple(int(s) for s in span), dtype=bool)
    grid[tuple(rel.T)] = True
    occ = np.argwhere(grid)  # distinct cells
    corners = []
    for axis, side, a, b in _FACES:
        step = np.zeros(3, dtype=np.int64)
        step[axis] = 1 if side else -1
        exposed = occ[~grid[tuple((occ + step).T)]]
        base = exposed.astype(np.float64)
        base[:, axis] += side
        quad = np.repeat(base[:, None, :], 4, axis=1)
        quad[:, :, a] += _SQUARE[:, 0]
        quad[:, :, b] += _SQUARE[:, 1]
        corners.append(quad)
    quads = (np.concatenate(corners) + lo) * res  # (F, 4, 3)
    n = len(quads)
    first = 4 * np.arange(n)[:, None]
    faces = np.concatenate([first + np.array([0, 1, 2]), first + np.array([0, 2, 3])])
    vertices = quads.reshape(-1, 3)
    return TriangleMesh(vertices, faces.astype(np.int64), np.tile(rgb, (len(vertices), 1)))
