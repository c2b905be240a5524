r"""Ground truth of a run: the true robot–person distance, from the logged (t_k, θ_k).

d_k = min over robot capsules i and body capsules j of every person of
‖closest points of segments a_i b_i and a_j b_j‖ − r_i − r_j [m] (≤ 0: contact), with the
robot at the *true* θ_k (never the measurement) and the people at t_k. Computed after the
run, in chunks of cycles at once (:func:`~hrica.geometry.capsule_distances`), so a real-time
loop is never slowed by it.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..geometry import capsule_distances
from ..robots.robot import Robot
from ..state import RobotState

__all__ = ["human_distances", "pair_distances"]


def segments_at(state: RobotState, people: Sequence[Any], q: Any, t: float) -> tuple[Any, ...]:
    """The robot's capsule segments at θ = ``q`` and the people's at ``t``: (a, b) end points
    [m], shapes (n_caps, 3) and (n_body, 3)."""
    state.update(q)
    c = state.capsules()
    segs = [p.model.segments(p.pose(float(t))) for p in people]
    return (np.array([x.a for x in c]), np.array([x.b for x in c]),
            np.concatenate([a for a, _ in segs]), np.concatenate([b for _, b in segs]))  # fmt: skip


def pair_distances(state: RobotState, people: Sequence, t: Any, q: Any, chunk: int) -> Iterator:
    """Per chunk of cycles s … e−1 of times ``t`` (K,) [s] and configurations ``q`` (K, n)
    [rad]: (s, e, D, a, b), D_ij(θ_k, t_k) of every robot capsule i and body capsule j, shape
    (e − s, n_caps, n_body) [m], and the body end points a, b, shape (e − s, 1, n_body, 3)."""
    rr = np.array([c.radius for c in state.capsules()])
    radii = np.concatenate([p.model.radii for p in people])
    for s in range(0, len(t), chunk):
        e = min(s + chunk, len(t))
        now = [segments_at(state, people, q[k], t[k]) for k in range(s, e)]
        ra, rb, ha, hb = (np.array([x[i] for x in now]) for i in range(4))
        ha, hb = ha[:, None], hb[:, None]
        D = capsule_distances(ra[:, :, None], rb[:, :, None], rr[None, :, None], ha, hb,
                              radii[None, None])  # fmt: skip
        yield s, e, D, ha, hb


def human_distances(
    robot: Robot,
    people: Sequence[Any],
    t: NDArray[np.float64],
    q: NDArray[np.float64],
    chunk: int = 512,
) -> NDArray[np.float64]:
    """d_k [m], shape (K,), for times ``t`` (K,) [s] and configurations ``q`` (K, n) [rad]
    (nan without people)."""
    out = np.full(len(t), np.nan)
    if people and len(t):
        for s, e, D, _, _ in pair_distances(RobotState(robot, q[0]), people, t, q, chunk):
            out[s:e] = D.min(axis=(1, 2))
    return out
