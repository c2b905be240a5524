r"""How optimistic the perceived obstacles are: perceived-minus-true closest distance.

Per control cycle (or frame), with d̂ the controller's closest link–obstacle distance (η_lim
when nothing is in range) and d the true closest distance between the robot's and the
person's capsules, the error is e = min(d̂, η_lim) − d [m]: positive = optimistic (the
robot believes the person farther than they are). Only cycles with d < η_lim count — beyond
the range of influence no obstacle term acts, whatever is perceived. The octree's own
conservatism (cells are boxes: −resolution·√3 at most) is on the negative side, so an
optimism beyond one cell means something real is missing (occlusion, the field of view, the
workspace crop, the self-filter margin).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

__all__ = ["perceived_distance_error"]


def perceived_distance_error(
    perceived: ArrayLike, true: ArrayLike, eta_lim: float = 0.6, cell: float = 0.02
) -> dict[str, float | int]:
    """Statistics of e = min(d̂, η_lim) − d over the cycles with d < η_lim.

    Args:
        perceived: d̂ per cycle [m] (η_lim or inf when nothing is in range), shape (K,).
        true: d per cycle [m], shape (K,).
        eta_lim: η_lim [m].
        cell: Octree cell size [m].

    Returns:
        ``perceived_distance_error_max_m``, ``perceived_distance_error_p99_m``,
        ``perceived_distance_optimistic_fraction`` (share of the counted cycles with
        e > cell) and ``perceived_distance_cycles`` (how many counted); NaN statistics when
        no cycle counts.
    """
    p = np.asarray(perceived, dtype=np.float64).reshape(-1)
    t = np.asarray(true, dtype=np.float64).reshape(-1)
    sel = t < eta_lim
    e = np.minimum(p[sel], eta_lim) - t[sel]
    if not len(e):
        nan = float("nan")
        return {
            "perceived_distance_error_max_m": nan,
            "perceived_distance_error_p99_m": nan,
            "perceived_distance_optimistic_fraction": nan,
            "perceived_distance_cycles": 0,
        }
    return {
        "perceived_distance_error_max_m": float(e.max()),
        "perceived_distance_error_p99_m": float(np.percentile(e, 99)),
        "perceived_distance_optimistic_fraction": float(np.mean(e > cell)),
        "perceived_distance_cycles": len(e),
    }
