"""Colours of the live view: distance ramp, cluster palette, cloud layers (RGB in [0, 1])."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import positive
from ..exceptions import InvalidParameterError

__all__ = [
    "CLUSTER_PALETTE",
    "EE_REPULSION_COLOUR",
    "LAYER_COLOURS",
    "REFERENCE_COLOUR",
    "cluster_colours",
    "distance_colour",
    "hex_colour",
]

#: Obstacle clusters, cycled by cluster id (blues, purples, pinks, brown: away from the red–green
#: distance ramp of the repulsion arrows and the yellow reference).
CLUSTER_PALETTE: NDArray[np.float64] = np.array(
    [
        [0.12, 0.47, 0.71],
        [0.00, 0.30, 0.55],
        [0.58, 0.40, 0.74],
        [0.09, 0.75, 0.81],
        [0.89, 0.47, 0.76],
        [0.55, 0.34, 0.29],
        [0.45, 0.10, 0.55],
        [0.30, 0.30, 0.90],
    ]
)
#: Colours of the rejected layers of the point cloud.
LAYER_COLOURS: dict[str, tuple[float, float, float]] = {
    "robot": (0.45, 0.45, 0.50),
    "outside_workspace": (0.25, 0.25, 0.25),
    "outside_influence": (0.70, 0.78, 0.85),
}
#: End-effector repulsive velocity f_r (magenta).
EE_REPULSION_COLOUR = (1.0, 0.0, 1.0)
#: Reference path (yellow).
REFERENCE_COLOUR = (1.0, 0.85, 0.0)


def distance_colour(distance: ArrayLike, eta_lim: float) -> NDArray[np.float64]:
    r"""Colour of a distance η against the influence range η_lim: green → yellow → red.

    With t = clip(η/η_lim, 0, 1): ``rgb = (min(1, 2(1 − t)), min(1, 2t), 0)``, so η ≥ η_lim is
    pure green (0, 1, 0), η = η_lim/2 yellow (1, 1, 0) and contact (η ≤ 0) pure red (1, 0, 0).

    Args:
        distance: Distances η [m], any shape (...).
        eta_lim: Influence range η_lim [m] (> 0).

    Returns:
        RGB, shape (..., 3).

    Raises:
        InvalidParameterError: ``eta_lim`` is not > 0 or a distance is NaN (±inf is fine).
    """
    eta_lim = positive(eta_lim, "eta_lim")
    d = np.asarray(distance, dtype=float)
    if np.isnan(d).any():
        raise InvalidParameterError(f"distances must not be NaN, got {d.tolist()}")
    t = np.clip(d / eta_lim, 0.0, 1.0)
    return np.stack([np.minimum(1.0, 2 * (1 - t)), np.minimum(1.0, 2 * t), np.zeros_like(t)], -1)


def cluster_colours(cluster_ids: ArrayLike) -> NDArray[np.float64]:
    """Colour of each obstacle point by its cluster id (ids ≥ 0, cycled), shape (N, 3)."""
    ids = np.asarray(cluster_ids, dtype=np.int64)
    return CLUSTER_PALETTE[np.mod(ids, len(CLUSTER_PALETTE))]


def hex_colour(rgb: ArrayLike) -> int:
    """``0xRRGGBB`` integer of an RGB triple in [0, 1] (what meshcat materials take)."""
    r, g, b = (round(255 * float(np.clip(c, 0.0, 1.0))) for c in np.asarray(rgb)[:3])
    return (r << 16) | (g << 8) | b
