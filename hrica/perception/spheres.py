r"""The paper's sphere decomposition of a link (§V-B, steps 3–5)."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validation import as_vector, positive, positive_int
from ..exceptions import InvalidParameterError

__all__ = ["LinkSpheres", "link_spheres"]


class LinkSpheres(NamedTuple):
    """Spheres that enclose one link (paper Fig. 2).

    Attributes:
        centres: Sphere centres, shape (n_p, 3) [m]: the two joints and the equidistant points
            between them.
        radius: Common radius r_s [m], with r_s² = (d/2)² + r² (step 5); step 6 subtracts it from
            the distances: η' = η − r_s.
        spacing: Distance d = ℓ/λ between consecutive centres [m].
    """

    centres: NDArray[np.float64]
    radius: float
    spacing: float


def link_spheres(p_a: ArrayLike, p_b: ArrayLike, r: float, lam: int) -> LinkSpheres:
    r"""Spheres along the link from joint J_i at ``p_a`` to joint J_{i+1} at ``p_b`` (steps 3–5).

    With ℓ = ‖p_b − p_a‖ and d = ℓ/λ (λ ∈ ℕ*), the centres are the n_p = ℓ/d + 1 = λ + 1
    equidistant points p_a + (i/λ)(p_b − p_a), i = 0..λ, and the radius r_s = √((d/2)² + r²)
    makes consecutive spheres cover the cylinder of radius r between them. A zero-length link
    gives one sphere of radius r.

    Args:
        p_a: Joint position J_i, shape (3,) [m].
        p_b: Joint position J_{i+1}, shape (3,) [m].
        r: Link radius r [m] (> 0).
        lam: λ, the number of intervals (a positive integer).
    """
    a = as_vector(p_a, 3, "p_a", InvalidParameterError)
    b = as_vector(p_b, 3, "p_b", InvalidParameterError)
    r = positive(r, "r")
    lam = positive_int(lam, "lam (λ)")
    length = float(np.linalg.norm(b - a))
    if length == 0.0:
        return LinkSpheres(a[None, :].copy(), r, 0.0)
    d = length / lam
    t = np.linspace(0.0, 1.0, lam + 1)[:, None]
    centres = a + t * (b - a)
    return LinkSpheres(centres, float(np.sqrt((d / 2) ** 2 + r**2)), d)
