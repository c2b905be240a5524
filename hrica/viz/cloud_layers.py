"""The layers of a filtered point cloud: what the perception filters decided for each point.

Integer labels, one per point: a cluster id ≥ 0 for a point kept as obstacle, or −fate
(:class:`~hrica.perception.PointFate`) for a rejected point; :func:`cloud_labels` makes them
from a :class:`~hrica.perception.PerceptionResult`'s ``fate`` and ``cluster``.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_points
from ..exceptions import InvalidParameterError
from ..perception.fate import PointFate

__all__ = ["CLOUD_LAYERS", "PointFate", "cloud_labels", "split_cloud"]

#: Layer names, in drawing order: kept obstacle points, then the three rejected sets.
CLOUD_LAYERS: tuple[str, ...] = ("obstacle", "robot", "outside_workspace", "outside_influence")
#: Label (−fate) → layer of a rejected point; noise is drawn with the far points.
_LAYER_OF_LABEL = {
    -PointFate.ROBOT_REMOVED: "robot",
    -PointFate.OUTSIDE_WORKSPACE: "outside_workspace",
    -PointFate.OUTSIDE_INFLUENCE: "outside_influence",
    -PointFate.NOISE: "outside_influence",
    -PointFate.BACKGROUND: "outside_workspace",  # the room
}
#: The labels of hrica ≤ 0.1 (hrica.viz.ROBOT == −1, ...): −fate of the same points.
_DEPRECATED = {
    "ROBOT": ("ROBOT_REMOVED", -PointFate.ROBOT_REMOVED),
    "OUTSIDE_WORKSPACE": ("OUTSIDE_WORKSPACE", -PointFate.OUTSIDE_WORKSPACE),
    "OUTSIDE_INFLUENCE": ("OUTSIDE_INFLUENCE", -PointFate.OUTSIDE_INFLUENCE),
}


def __getattr__(name: str) -> Any:
    """The deprecated labels (also ``hrica.viz.__getattr__``), with a DeprecationWarning."""
    if name not in _DEPRECATED:
        raise AttributeError(f"module 'hrica.viz' has no attribute {name!r}")
    fate, value = _DEPRECATED[name]
    warnings.warn(
        f"hrica.viz.{name} is deprecated: a rejected point's label is -PointFate, "
        f"here -PointFate.{fate} == {value} (hrica.perception.PointFate; "
        "hrica.viz.cloud_labels(fate, cluster) builds the labels)",
        DeprecationWarning,
        stacklevel=2,
    )
    return value


def cloud_labels(fate: ArrayLike, cluster: ArrayLike) -> NDArray[np.int64]:
    """Labels for :func:`split_cloud`: the cluster id of a kept point, else −fate, shape (N,).

    Args:
        fate: :class:`~hrica.perception.PointFate` of each point, shape (N,).
        cluster: Cluster id of each point (used where fate is KEPT), shape (N,).
    """
    f = np.asarray(fate, dtype=np.int64)
    c = np.asarray(cluster, dtype=np.int64)
    if f.shape != c.shape or f.ndim != 1:
        raise InvalidParameterError(
            f"fate and cluster must be two (N,) arrays, got shapes {f.shape} and {c.shape}"
        )
    return np.where(f == PointFate.KEPT, c, -f)


def _cloud(x: ArrayLike, name: str) -> NDArray[np.float64]:
    a = np.asarray(x, dtype=float)
    return np.zeros((0, 3)) if a.size == 0 else as_points(a, name)


def split_cloud(
    points: ArrayLike | Mapping[str, ArrayLike],
    labels: ArrayLike | None = None,
    *,
    cluster_ids: ArrayLike | None = None,
) -> dict[str, tuple[NDArray[np.float64], NDArray[np.int64]]]:
    """Split a labelled cloud into its layers.

    Args:
        points: Points (N, 3) [m] with ``labels``, or a mapping layer → points (N_k, 3).
        labels: (N,) integers: cluster id ≥ 0 for a kept point, −fate
            (:class:`~hrica.perception.PointFate`) for a rejected one (:func:`cloud_labels`).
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
    bad = lab[(lab < 0) & ~np.isin(lab, list(_LAYER_OF_LABEL))]
    if len(bad):
        raise InvalidParameterError(
            f"unknown labels {sorted(set(bad.tolist()))}: use a cluster id >= 0 or -fate, "
            + ", ".join(f"{-f}: {f.name}" for f in PointFate if f != PointFate.KEPT)
        )
    keep = lab >= 0
    out["obstacle"] = (pts[keep], lab[keep])
    for name in CLOUD_LAYERS[1:]:
        sel = np.isin(lab, [c for c, layer in _LAYER_OF_LABEL.items() if layer == name])
        out[name] = (pts[sel], np.zeros(int(sel.sum()), dtype=np.int64))
    return out
