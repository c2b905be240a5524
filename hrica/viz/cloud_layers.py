"""The layers of a filtered point cloud: what the perception filters decided for each point.

Integer labels, one per point: a cluster id ≥ 0 for a point kept as obstacle, or one of the
negative codes below for a rejected point.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..exceptions import InvalidParameterError

__all__ = [
    "CLOUD_LAYERS",
    "OUTSIDE_INFLUENCE",
    "OUTSIDE_WORKSPACE",
    "ROBOT",
    "split_cloud",
]

#: Label of a point removed as the robot's own body.
ROBOT = -1
#: Label of a point outside the workspace box.
OUTSIDE_WORKSPACE = -2
#: Label of a point farther than the influence range η_lim from the robot.
OUTSIDE_INFLUENCE = -3

#: Layer names, in drawing order: kept obstacle points, then the three rejected sets.
CLOUD_LAYERS: tuple[str, ...] = ("obstacle", "robot", "outside_workspace", "outside_influence")
_CODE = {
    "robot": ROBOT,
    "outside_workspace": OUTSIDE_WORKSPACE,
    "outside_influence": OUTSIDE_INFLUENCE,
}


def _cloud(x: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=float)
    if a.size == 0:
        return np.zeros((0, 3))
    if a.ndim != 2 or a.shape[1] != 3:
        raise InvalidParameterError(f"{name} must have shape (N, 3), got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise InvalidParameterError(f"{name} has non-finite points")
    return a


def split_cloud(
    points: ArrayLike | Mapping[str, ArrayLike],
    labels: ArrayLike | None = None,
    *,
    cluster_ids: ArrayLike | None = None,
) -> dict[str, tuple[NDArray[np.float64], NDArray[np.int64]]]:
    """Split a labelled cloud into its layers.

    Args:
        points: Points (N, 3) [m] with ``labels``, or a mapping layer → points (N_k, 3).
        labels: (N,) integers: cluster id ≥ 0, :data:`ROBOT`, :data:`OUTSIDE_WORKSPACE` or
            :data:`OUTSIDE_INFLUENCE`.
        cluster_ids: With a mapping, the (N_obstacle,) cluster ids of the ``"obstacle"`` layer
            (default all 0).

    Returns:
        For every name of :data:`CLOUD_LAYERS`: (points (N_k, 3), cluster ids (N_k,)); the ids
        are 0 outside the obstacle layer.

    Raises:
        InvalidParameterError: Wrong shapes, unknown labels or layer names, non-finite points.
    """
    out: dict[str, tuple[NDArray[np.float64], NDArray[np.int64]]] = {}
    if isinstance(points, Mapping):
        if labels is not None:
            raise InvalidParameterError(
                "give labels with an (N, 3) array, not with a layer mapping"
            )
        unknown = set(points) - set(CLOUD_LAYERS)
        if unknown:
            raise InvalidParameterError(
                f"unknown cloud layers {sorted(unknown)}; layers: {', '.join(CLOUD_LAYERS)}"
            )
        for name in CLOUD_LAYERS:
            pts = _cloud(points.get(name, np.zeros((0, 3))), f"points[{name!r}]")
            ids = np.zeros(len(pts), dtype=np.int64)
            if name == "obstacle" and cluster_ids is not None:
                ids = np.asarray(cluster_ids, dtype=np.int64).reshape(-1)
                if ids.shape != (len(pts),) or (ids < 0).any():
                    raise InvalidParameterError(
                        f"cluster_ids must be {len(pts)} integers >= 0, got shape {ids.shape}"
                    )
            out[name] = (pts, ids)
        return out
    if cluster_ids is not None:
        raise InvalidParameterError("cluster_ids goes with a layer mapping; put ids in labels")
    pts = _cloud(points, "points")
    if labels is None:
        lab = np.zeros(len(pts), dtype=np.int64)
    else:
        lab_f = np.asarray(labels)
        if lab_f.shape != (len(pts),) or not np.issubdtype(lab_f.dtype, np.integer):
            raise InvalidParameterError(
                f"labels must be ({len(pts)},) integers, "
                f"got shape {lab_f.shape} dtype {lab_f.dtype}"
            )
        lab = lab_f.astype(np.int64)
    bad = lab[(lab < 0) & ~np.isin(lab, list(_CODE.values()))]
    if len(bad):
        raise InvalidParameterError(
            f"unknown labels {sorted(set(bad.tolist()))}: use a cluster id >= 0, "
            f"ROBOT={ROBOT}, OUTSIDE_WORKSPACE={OUTSIDE_WORKSPACE}, "
            f"OUTSIDE_INFLUENCE={OUTSIDE_INFLUENCE}"
        )
    keep = lab >= 0
    out["obstacle"] = (pts[keep], lab[keep])
    for name, code in _CODE.items():
        sel = lab == code
        out[name] = (pts[sel], np.zeros(int(sel.sum()), dtype=np.int64))
    return out
