r"""The paper's sphere distance (§V-B, steps 3–6): link spheres against the obstacle points.

Each link capsule (segment a–b, radius r) is covered by λ + 1 spheres of radius r_s
(:func:`hrica.perception.link_spheres`); the distance of the link to a sensed obstacle is
the smallest distance from a sphere centre c_j to a point p of the obstacle, minus the radius
(step 6):

    η'_{L,O} = min_{j, p} ‖c_j − p‖ − r_s.

The normal is n = (c_j − p)/‖c_j − p‖ and the gradient is ∇η' = J_p(c_j)ᵀ n with the Jacobian
of the centre c_j. The link witness is reported on the sphere surface, p_L = c_j − r_s n; the
point Jacobian of p_L gives the same gradient (Q(r_s n)ᵀ n = 0).

Since r_s ≥ r the spheres bulge out of the capsule between centres: η' underestimates the
capsule distance by up to r_s − r (the safe side, like the octree's cell bound).

Nearest points come from a ``scipy.spatial.cKDTree`` per obstacle (built once per obstacle
object, i.e. once per perception frame).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from .._validation import positive_int
from ..exceptions import InvalidParameterError
from ..obstacles import Obstacle
from ..perception import link_spheres

__all__ = ["SphereDistance"]


class SphereDistance:
    """Sphere-decomposition distances of capsules to sensed obstacles, with cached KD-trees.

    Args:
        eta_lim: Cutoff η_lim [m]: points farther than η_lim + r_s from every centre are ignored.
        lam: λ (intervals per link); ``None`` picks λ = ⌈ℓ / r⌉ per link.
    """

    def __init__(self, eta_lim: float, lam: int | None = None) -> None:
        self.lam = None if lam is None else positive_int(lam, "lam (λ)")
        self.eta_lim = float(eta_lim)
        self._trees: dict[int, tuple[NDArray[np.float64], object]] = {}

    def begin(self, obstacles: Sequence[Obstacle]) -> None:
        """Keep the KD-trees of the obstacles of this call, drop the others."""
        if not self._trees:  # the exact path never builds one: nothing to drop
            return
        keep = {id(o.points) for o in obstacles if o.points is not None}
        self._trees = {k: v for k, v in self._trees.items() if k in keep}

    def _tree(self, points: NDArray[np.float64]):
        entry = self._trees.get(id(points))
        if entry is None or entry[0] is not points:
            entry = (points, cKDTree(points))
            self._trees[id(points)] = entry
        return entry[1]

    def spheres(self, seg: tuple[NDArray[np.float64], NDArray[np.float64], float]):
        """The link spheres of a capsule segment (a, b, r) with this λ."""
        a, b, r = seg
        lam = self.lam
        if lam is None:
            lam = max(1, math.ceil(float(np.linalg.norm(b - a)) / r))
        return link_spheres(a, b, r, lam)

    def pair(self, seg, obs: Obstacle):
        """η', p_O, p_L, n of one capsule against one sensed obstacle, or ``None`` if free."""
        if obs.points is None:
            raise InvalidParameterError(
                f"obstacle {obs.label!r} has no points: the sphere method needs a point cloud"
            )
        sp = self.spheres(seg)
        bound = self.eta_lim + sp.radius
        d, idx = self._tree(obs.points).query(sp.centres, k=1, distance_upper_bound=bound)
        j = int(np.argmin(d))
        if not np.isfinite(d[j]) or d[j] >= bound:
            return None
        c, p = sp.centres[j], obs.points[int(idx[j])]
        eta = float(d[j]) - sp.radius
        v = c - p
        nv = float(np.linalg.norm(v))
        if nv < 1e-12:  # a point exactly at a centre: direction from the obstacle centroid
            v = c - np.asarray(obs.centroid, dtype=float)
            nv = float(np.linalg.norm(v))
            n = np.array([0.0, 0.0, 1.0]) if nv < 1e-12 else v / nv
        else:
            n = v / nv
        return eta, p.copy(), c - sp.radius * n, n
