r"""The link potential field: σ = Σ_k Σ_L ∇U_{L,O_k} for the null-space term (§IV-A, eqs 14–17).

With η_{L,O} and ∇η_{L,O} = J_p(p_L)ᵀ n from :class:`~hrica.avoidance.LinkDistanceCalculator`,

    ∇U_{L,O} = −k/η² (1/η − 1/η_lim) ∇η        (η ≤ η_lim, else 0),
    σ = Σ_k Σ_L ∇U_{L,O_k}                     (eq 16, summed over all links L),

and the controller uses μ = W⁻¹ σ in u = J_w^† v_c + α (I − J_w^† J) μ (eq 14). Since
∇U = s ∇η with s ≤ 0, the paper's negative gain α = −10⁻² makes α σ a positive multiple of
∇η: the null-space motion increases the distances.

Saturation: U and ∇U grow without bound as η → 0, and a contact (η ≤ 0) has no meaningful
distance. Below ``eta_min`` the formula is evaluated at η_min — the largest repulsion the field
produces — and the pair is flagged ``saturated`` (``contact`` when η ≤ 0). Values never become
inf or NaN.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from .. import fast
from .._validation import positive
from ..exceptions import InvalidParameterError
from ..obstacles import Obstacle
from ..state import RobotState
from .link_distances import DistanceMethod, LinkDistanceCalculator, LinkDistances
from .potential import potential, potential_gradient_scale

__all__ = ["LinkFieldResult", "LinkPotentialField"]


class LinkFieldResult(NamedTuple):
    """What :meth:`LinkPotentialField.compute` returns (n_l links × n_o obstacles, n joints).

    Attributes:
        sigma: σ = Σ_k Σ_L ∇U_{L,O_k}, shape (n,) (eq 16).
        distances: The link distances, witness points, normals and ∇η it was computed from.
        eta: The η used in the formula, max(η, η_min) for pairs in range, shape (n_l, n_o) [m].
        potentials: U_{L,O}, shape (n_l, n_o) (0 for free pairs).
        scales: s = dU/dη with ∇U = s ∇η, shape (n_l, n_o) (≤ 0).
        saturated: η < η_min, evaluated at η_min, shape (n_l, n_o).
        contact: η ≤ 0, shape (n_l, n_o).

    The per-pair terms :attr:`gradients` and :attr:`link_contributions` are computed when read
    (the control loop needs σ only).
    """

    sigma: NDArray[np.float64]
    distances: LinkDistances
    eta: NDArray[np.float64]
    potentials: NDArray[np.float64]
    scales: NDArray[np.float64]
    saturated: NDArray[np.bool_]
    contact: NDArray[np.bool_]

    @property
    def gradients(self) -> NDArray[np.float64]:
        """∇U_{L,O} = s ∇η per pair, shape (n_l, n_o, n)."""
        return self.scales[:, :, None] * self.distances.gradients

    @property
    def link_contributions(self) -> NDArray[np.float64]:
        """Σ_k ∇U_{L,O_k} of each link, shape (n_l, n)."""
        return self.gradients.sum(axis=1)

    @property
    def forces(self) -> NDArray[np.float64]:
        """Repulsive terms f_{L,O} = −∇U_{L,O} (eq 17), shape (n_l, n_o, n)."""
        return -self.gradients

    @property
    def any_contact(self) -> bool:
        """True if some link touches some obstacle (η ≤ 0)."""
        return bool(self.contact.any())


class LinkPotentialField:
    """Repulsive potential field of all links against all obstacles (paper §IV-A).

    Args:
        k: Gain k_{L,O} > 0 (the paper: 5).
        eta_lim: Range of influence η_lim > 0 [m] (the paper: 0.6 m); also the Coal cutoff.
        eta_min: Saturation distance 0 < η_min < η_lim [m]: below it the repulsion is held at
            its value at η_min (default 0.02 m, about one octree cell, below which octree
            distances carry no information: they are conservative by up to resolution·√3).
        distance: ``"exact"`` (Coal, default) or ``"spheres"`` (the paper's step 6).
        lam: λ of the sphere decomposition (``None``: λ = ⌈ℓ / r⌉ per link).
        seed_cutoff: Seed Coal with η_lim (see :class:`LinkDistanceCalculator`).
        warm_start: Tighten the seed with the previous call's witnesses.
    """

    def __init__(
        self,
        k: float = 5.0,
        eta_lim: float = 0.6,
        eta_min: float = 0.02,
        *,
        distance: DistanceMethod = "exact",
        lam: int | None = None,
        seed_cutoff: bool = True,
        warm_start: bool = True,
    ) -> None:
        self.k = positive(k, "k")
        self.eta_lim = positive(eta_lim, "eta_lim")
        self.eta_min = positive(eta_min, "eta_min")
        if self.eta_min >= self.eta_lim:
            raise InvalidParameterError(
                f"eta_min must be < eta_lim = {self.eta_lim}, got {eta_min!r}"
            )
        if distance not in ("exact", "spheres"):
            raise InvalidParameterError(f"distance must be one of exact, spheres, got {distance!r}")
        self.distance = distance
        self._kw = dict(distance=distance, lam=lam, seed_cutoff=seed_cutoff, warm_start=warm_start)
        self._calc: LinkDistanceCalculator | None = None

    def calculator(self, state: RobotState) -> LinkDistanceCalculator:
        """The distance calculator for ``state.robot`` (created on first use, then reused)."""
        if self._calc is None or self._calc.robot is not state.robot:
            self._calc = LinkDistanceCalculator(state.robot, self.eta_lim, **self._kw)
        return self._calc

    def compute(self, state: RobotState, obstacles: Sequence[Obstacle]) -> LinkFieldResult:
        """σ and all per-pair terms at the state's configuration (see the module docstring)."""
        dist = self.calculator(state).compute(state, obstacles)
        return self.from_distances(dist)

    def from_distances(self, dist: LinkDistances) -> LinkFieldResult:
        """The field terms from already computed :class:`LinkDistances`.

        Per pair in range, η ← max(η, η_min), U = :func:`potential` and
        s = :func:`potential_gradient_scale` at that η (free pairs: η_lim, 0, 0); then
        σ = Σ_{L,k} s ∇η (eq 16) as one product. With :mod:`hrica.fast` on, the per-pair part
        runs as the compiled :func:`_field_terms` (tested equal to these functions).
        """
        inside = dist.within
        d = dist.distances
        shape = d.shape
        n = dist.gradients.shape[2]
        k, lim, eta_min = self.k, self.eta_lim, self.eta_min
        kernel = _compiled_field_terms()
        if kernel is not None:
            terms = np.empty((3, *shape))
            saturated = np.empty(shape, dtype=bool)
            bad = kernel(d, inside, k, lim, eta_min, terms, saturated)
            eta, pot, s = terms[0], terms[1], terms[2]
            if bad:
                _finite_eta(eta[inside])
            any_in = bool(inside.any())
        else:
            eta, pot, s, saturated, any_in = _field_terms_numpy(d, inside, k, lim, eta_min)
        if any_in:  # σ = Σ_k Σ_L s_{L,O} ∇η_{L,O} (eq 16), one product over the pairs
            sigma = s.reshape(-1) @ dist.gradients.reshape(-1, n)
        else:
            sigma = np.zeros(n)
        return LinkFieldResult(
            sigma, dist, eta, pot, s.reshape(shape), saturated, dist.contact.copy()
        )


def _finite_eta(e: NDArray[np.float64]) -> None:
    if not np.isfinite(e).all():
        bad = e[~np.isfinite(e)][0]
        raise InvalidParameterError(
            f"eta (η) must be finite and > 0 (saturate it at η_min first), got {bad!r}"
        )


def _field_terms_numpy(d, inside, k: float, lim: float, eta_min: float):
    """(η, U, s, saturated, any in range) with the definitions :func:`potential` and
    :func:`potential_gradient_scale` at max(η, η_min) on the pairs in range."""
    eta = np.full(d.shape, lim)
    pot = np.zeros(d.shape)
    s = np.zeros(d.shape)
    if not inside.any():
        return eta, pot, s, np.zeros(d.shape, dtype=bool), False
    e = np.maximum(d[inside], eta_min)  # NaN stays NaN
    _finite_eta(e)
    eta[inside] = e
    pot[inside] = potential(e, k, lim)
    s[inside] = potential_gradient_scale(e, k, lim)
    return eta, pot, s, inside & (d < eta_min), True


def _field_terms(d, inside, k, lim, eta_min, terms, sat):
    """The per-pair terms of :func:`_field_terms_numpy` in one loop (compiled by Numba),
    written into ``terms`` (3, n_l, n_o) = (η, U, s) and ``sat``; returns True if an η in
    range is not finite."""
    n_l, n_o = d.shape
    bad = False
    for i in range(n_l):
        for j in range(n_o):
            terms[1, i, j] = 0.0
            terms[2, i, j] = 0.0
            sat[i, j] = False
            if not inside[i, j]:
                terms[0, i, j] = lim
                continue
            v = d[i, j]
            e = eta_min if v <= eta_min else v  # max(η, η_min); NaN stays NaN
            terms[0, i, j] = e
            sat[i, j] = v < eta_min
            if not math.isfinite(e):
                bad = True
                continue
            if e <= lim:  # U = 0 beyond η_lim
                x = 1.0 / e - 1.0 / lim
                terms[1, i, j] = 0.5 * k * (x * x)
                terms[2, i, j] = -k / (e * e) * x
    return bad


_kernel: list = []


def _compiled_field_terms():
    """:func:`_field_terms` compiled (on first use), or ``None`` when :mod:`hrica.fast` is off."""
    if not fast.enabled():
        return None
    if not _kernel:
        import numba

        _kernel.append(numba.njit(cache=True)(_field_terms))
    return _kernel[0]
