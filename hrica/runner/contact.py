r"""Who moved: the robot-induced rate of the ground-truth distance in contact (issue #12).

For cycle k with the robot at the true θ_k and the people at t_k, every robot capsule i and
body capsule j at distance D_ij(θ_k, t_k) ≤ ``near`` (in contact or within 1 cm) gets the rate
of its distance caused by the **robot's own motion** over the period,

.. math::
    \dot d^{robot}_{ij,k} = \frac{D_{ij}(\theta_{k+1}, t_k) - D_{ij}(\theta_k, t_k)}{\Delta t}
    \quad [m/s]

(the people frozen at t_k: their own motion does not count). A cycle is a *robot approach*
when the smallest such rate is below −``tolerance`` (1 mm/s): the robot reduced the distance
of a pair that was touching or nearly touching a person. Computed after the run from the
logged (t_k, θ_k), in chunks (:func:`~hrica.geometry.capsule_distances`).

Keys (:func:`contact_keys`): ``robot_approach_contacts`` (robot-approach cycles: must be 0),
``contacts_robot_still_or_retreating`` (contact cycles, d ≤ 0, that are not robot approaches),
``contact_time_s`` (time in contact [s]).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from ..geometry import capsule_distances
from ..robots.robot import Robot
from ..state import RobotState
from .ground_truth import pair_distances

__all__ = ["ContactRates", "contact_keys", "contact_rates"]


class ContactRates(NamedTuple):
    """Per cycle: the ground-truth distance and the robot-induced rate of the near pairs.

    Attributes:
        distance: min_ij D_ij(θ_k, t_k), shape (K,) [m] (nan without people).
        rate: min over the pairs within ``near`` of the robot-induced rate, shape (K,)
            [m/s] (nan: no pair that close, or the last cycle).
        dt: The period [s].
    """

    distance: NDArray[np.float64]
    rate: NDArray[np.float64]
    dt: float


def contact_rates(
    robot: Robot,
    people: Sequence[Any],
    t: NDArray[np.float64],
    q: NDArray[np.float64],
    near: float = 0.01,
    chunk: int = 256,
) -> ContactRates:
    """The :class:`ContactRates` of a logged run: times ``t`` (K,) [s], configurations
    ``q`` (K, n) [rad] at a constant period."""
    K = len(t)
    dt = float(t[1] - t[0]) if K > 1 else float("nan")
    dist = np.full(K, np.nan)
    rate = np.full(K, np.nan)
    if not people or K == 0:
        return ContactRates(dist, rate, dt)
    state = RobotState(robot, q[0])
    rr = np.array([c.radius for c in state.capsules()])
    hr = np.concatenate([p.model.radii for p in people])
    for s, e, D0, ha, hb in pair_distances(state, people, t, q, chunk):
        dist[s:e] = D0.min(axis=(1, 2))
        close = D0 <= near
        ks = [k for k in range(s, e) if k + 1 < K and close[k - s].any()]
        for k in ks:  # the robot one period later, the people still at t_k
            state.update(q[k + 1])
            c = state.capsules()
            ra1 = np.array([x.a for x in c])[:, None]
            rb1 = np.array([x.b for x in c])[:, None]
            D1 = capsule_distances(
                ra1, rb1, rr[:, None], ha[k - s], hb[k - s], hr[None]
            )  # fmt: skip
            m = close[k - s]
            rate[k] = float(((D1 - D0[k - s]) / dt)[m].min())
    return ContactRates(dist, rate, dt)


def contact_keys(rates: ContactRates, tolerance: float = 1e-3) -> dict[str, float | int]:
    """``robot_approach_contacts``, ``contacts_robot_still_or_retreating``, ``contact_time_s``
    (module docstring; ``tolerance`` [m/s])."""
    d, r = rates.distance, rates.rate
    approach = np.isfinite(r) & (r < -tolerance)
    contact = np.isfinite(d) & (d <= 0.0)
    return {
        "robot_approach_contacts": int(approach.sum()),
        "contacts_robot_still_or_retreating": int((contact & ~approach).sum()),
        "contact_time_s": float(contact.sum() * rates.dt) if len(d) > 1 else 0.0,
    }
