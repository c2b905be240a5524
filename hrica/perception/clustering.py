"""Euclidean clustering of a point cloud by connected voxels.

Points are binned into cubic voxels of side ``cell``; two occupied voxels are connected when
they touch (26-neighbourhood), and a cluster is a connected component. Two points in one
cluster are thus linked by a chain of points with gaps < 2·√3·cell; two points farther than
that apart with nothing between them land in different clusters (points closer than
``cell`` always share or touch a voxel). Components are found by vectorised label
propagation with pointer jumping on the voxel graph (numpy only).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .. import fast
from .._validation import positive, positive_int
from ..exceptions import InvalidParameterError
from . import _kernels

__all__ = ["Clusters", "euclidean_clusters"]

# the 13 "forward" neighbours of the 26-neighbourhood (the other 13 are their negatives)
_OFFSETS = np.array(
    [(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1) if (i, j, k) > (0, 0, 0)]
)


#: Largest dense voxel grid [cells] the compiled path allocates (else the numpy path).
_DENSE_GRID_CELLS = 8_000_000


class Clusters(NamedTuple):
    """Cluster labels of a cloud.

    Attributes:
        labels: Cluster index of each point, shape (N,); −1 for points in clusters smaller
            than ``min_points`` (noise).
        sizes: Number of points of each kept cluster, shape (K,), largest first.
    """

    labels: NDArray[np.int64]
    sizes: NDArray[np.int64]

    @property
    def count(self) -> int:
        """Number of clusters K."""
        return len(self.sizes)


def euclidean_clusters(points: ArrayLike, cell: float = 0.05, min_points: int = 30) -> Clusters:
    """Cluster ``points`` (N, 3) [m] into connected voxel components of side ``cell`` [m].

    Clusters are numbered by decreasing size; clusters with fewer than ``min_points`` points
    get label −1.

    Raises:
        InvalidParameterError: bad shape, non-finite points, cell ≤ 0, min_points < 1.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3:
        raise InvalidParameterError(f"points must have shape (N, 3), got {p.shape}")
    cell = positive(cell, "cell")
    min_points = positive_int(min_points, "min_points")
    if len(p) == 0:
        return Clusters(np.zeros(0, np.int64), np.zeros(0, np.int64))
    if fast.enabled():
        comp, nc, status = _kernels.voxel_clusters(
            np.ascontiguousarray(p), 1.0 / cell, _DENSE_GRID_CELLS
        )
        if status == 1:
            raise InvalidParameterError("points contain NaN or inf")
        if status == 0:
            return _number_by_size(comp, int(nc), min_points)
    if not np.all(np.isfinite(p)):
        raise InvalidParameterError("points contain NaN or inf")
    # voxel indices per coordinate, ≥ 1 so that every neighbour index is ≥ 0; done column by
    # column (axis-0 reductions and (N, 3) temporaries are slow in numpy)
    cols = [((p[:, k] - p[:, k].min()) * (1.0 / cell)).astype(np.int64) + 1 for k in range(3)]
    dims = [int(c.max()) + 2 for c in cols]
    keys = (cols[0] * dims[1] + cols[1]) * dims[2] + cols[2]
    vox, inverse = np.unique(keys, return_inverse=True)
    nv = len(vox)
    src_list, dst_list = [], []
    for di, dj, dk in _OFFSETS:
        nb = vox + (di * dims[1] + dj) * dims[2] + dk
        pos = np.searchsorted(vox, nb)
        pos = np.minimum(pos, nv - 1)
        hit = vox[pos] == nb
        src_list.append(np.flatnonzero(hit))
        dst_list.append(pos[hit])
    src = np.concatenate(src_list)
    dst = np.concatenate(dst_list)
    label = np.arange(nv)
    while True:
        m = np.minimum(label[src], label[dst])
        new = label.copy()
        np.minimum.at(new, src, m)
        np.minimum.at(new, dst, m)
        new = new[new]  # pointer jumping
        new = new[new]
        if np.array_equal(new, label):
            break
        label = new
    roots, comp = np.unique(label, return_inverse=True)
    return _number_by_size(comp[inverse.reshape(-1)], len(roots), min_points)


def _number_by_size(point_comp: NDArray[np.int64], n_comp: int, min_points: int) -> Clusters:
    """Renumber components by decreasing size (ties: lower id first); small ones → −1."""
    sizes = np.bincount(point_comp, minlength=n_comp)
    order = np.argsort(-sizes, kind="stable")
    keep = sizes[order] >= int(min_points)
    remap = np.full(n_comp, -1, dtype=np.int64)
    remap[order[keep]] = np.arange(int(keep.sum()))
    return Clusters(remap[point_comp], sizes[order[keep]].astype(np.int64))
