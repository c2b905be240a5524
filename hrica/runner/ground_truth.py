r"""Ground truth of a run: the true robot–person distance, from the logged (t_k, θ_k).

d_k = min over robot capsules i and body capsules j of every person of
‖closest points of segments a_i b_i and a_j b_j‖ − r_i − r_j [m] (≤ 0: contact), with the
robot at the *true* θ_k (never the measurement) and the people at t_k. Computed after the
run, in chunks of cycles at once (:func:`~hrica.geometry.capsule_distances`), so a real-time
loop is never slowed by it.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..geometry import capsule_distances
from ..robots.robot import Robot
from ..state import RobotState

__all__ = ["human_distances"]


def segments_at(state: RobotState, people: Sequence[Any], q: Any, t: float) -> tuple[Any, ...]:
    """The robot's capsule segments at θ = ``q`` and the people's at ``t``: (a, b) end points
    [m], shapes (n_caps, 3) and (n_body, 3)."""
    state.update(q)
    c = state.capsules()
    segs = [p.model.segments(p.pose(float(t))) for p in people]
    return (np.array([x.a for x in c]), np.array([x.b for x in c]),
            np.concatenate([a for a, _ in segs]), np.concatenate([b for _, b in segs]))  # fmt: skip


def human_distances(
    robot: Robot,
    people: Sequence[Any],
    t: NDArray[np.float64],
    q: NDArray[np.float64],
    chunk: int = 512,
) -> NDArray[np.float64]:
    """d_k [m], shape (K,), for times ``t`` (K,) [s] and configurations ``q`` (K, n) [rad]
    (nan without people)."""
    K = len(t)
    out = np.full(K, np.nan)
    if not people or K == 0:
        return out
    state = RobotState(robot, q[0])
    caps = state.capsules()
    rr = np.array([c.radius for c in caps])
    radii = np.concatenate([p.model.radii for p in people])
    n_caps, n_body = len(caps), len(radii)
    for s in range(0, K, chunk):
        e = min(s + chunk, K)
        m = e - s
        ra, rb = np.empty((m, n_caps, 3)), np.empty((m, n_caps, 3))
        ha, hb = np.empty((m, n_body, 3)), np.empty((m, n_body, 3))
        for i, k in enumerate(range(s, e)):
            ra[i], rb[i], ha[i], hb[i] = segments_at(state, people, q[k], t[k])
        d = capsule_distances(
            ra[:, :, None], rb[:, :, None], rr[None, :, None],
            ha[:, None], hb[:, None], radii[None, None],
        )  # fmt: skip
        out[s:e] = d.min(axis=(1, 2))
    return out
