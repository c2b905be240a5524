"""Metrics of a closed-loop run: the ``metrics`` block of every run's JSON, in one place.

:class:`RunLog` is what :func:`hrica.runner.run` records per cycle; :func:`compute_metrics`
gives the free-space block, :func:`run_metrics` the whole block of a run (free space, measured
times beside, the people's ground truth, sensing and robot extras).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["RunLog", "command_violations", "compute_metrics", "run_metrics", "trim"]


@dataclass
class RunLog:
    """Per-cycle records of a run (arrays grow by preallocation; see :meth:`allocate`).

    Attributes:
        t: Time [s], shape (K,).
        q: Joint angles, shape (K, n) [rad].
        u: Commands, shape (K, n) [rad/s].
        p: End-effector position, shape (K, 3) [m].
        p_d: Desired position, shape (K, 3) [m].
        e_p: Position error, shape (K, 3) [m].
        e_qv_norm: ‖e_qv‖, shape (K,).
        cycle_time: Controller cycle wall time, shape (K,) [s].
        link_distance: Distance of each link to the closest obstacle, shape (K, L) [m] (inf: free).
        human_distance: Ground-truth robot–human distance, shape (K,) [m] (nan without human).
        f_r_norm: ‖f_r‖, shape (K,) [m/s].
        link_names: Names of the links of ``link_distance``.
        joint_limit_violation: The robot hit a hard stop or left its limits in the cycle's
            step, shape (K,) bool.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    u: NDArray[np.float64]
    p: NDArray[np.float64]
    p_d: NDArray[np.float64]
    e_p: NDArray[np.float64]
    e_qv_norm: NDArray[np.float64]
    cycle_time: NDArray[np.float64]
    link_distance: NDArray[np.float64]
    human_distance: NDArray[np.float64]
    f_r_norm: NDArray[np.float64]
    link_names: list[str] = field(default_factory=list)
    joint_limit_violation: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, bool))

    @classmethod
    def allocate(cls, cycles: int, n: int, links: list[str]) -> RunLog:
        """Preallocate a log of ``cycles`` records for ``n`` joints and ``links``."""
        z = np.zeros
        return cls(
            z(cycles), z((cycles, n)), z((cycles, n)), z((cycles, 3)), z((cycles, 3)),
            z((cycles, 3)), z(cycles), z(cycles), np.full((cycles, len(links)), np.inf),
            np.full(cycles, np.nan), z(cycles), list(links), np.zeros(cycles, bool),
        )  # fmt: skip


def compute_metrics(
    log: RunLog, lower: NDArray[np.float64], upper: NDArray[np.float64], vmax: NDArray[np.float64]
) -> dict[str, float | int]:
    """The free-space metrics of the experiment JSON (foundation contract)."""
    e = np.linalg.norm(log.e_p, axis=1)
    margin = np.minimum(log.q - lower, upper - log.q)
    finite = np.isfinite(log.u).all(axis=1)
    ratio = np.abs(log.u) / vmax
    return {
        "position_error_rms_m": float(np.sqrt(np.mean(e**2))),
        "position_error_max_m": float(e.max()),
        "position_error_final_m": float(e[-1]),
        "orientation_error_max": float(log.e_qv_norm.max()),
        "orientation_error_final": float(log.e_qv_norm[-1]),
        "joint_limit_margin_min_rad": float(margin.min()),
        "joint_speed_ratio_max": float(np.nanmax(np.where(np.isfinite(ratio), ratio, np.nan))),
        "nonfinite_commands": int((~finite).sum()),
        "cycles": len(log.t),
    }


def trim(log: RunLog, k: int) -> RunLog:
    """The first ``k`` records of ``log`` (a real-time run that ended early)."""
    cut = {f.name: getattr(log, f.name)[:k] for f in fields(RunLog) if f.name != "link_names"}
    return RunLog(**cut, link_names=list(log.link_names))


def command_violations(u: NDArray[np.float64], vmax: NDArray[np.float64]) -> tuple[int, int]:
    """Commands u (K, n) [rad/s] that are not finite, and finite ones beyond the velocity
    limits ``vmax`` (n,) (by more than 1e-9 relative)."""
    finite = np.isfinite(u).all(axis=1)
    return int((~finite).sum()), int((np.abs(u[finite]) > vmax * (1 + 1e-9)).any(axis=1).sum())


def run_metrics(
    log: RunLog,
    robot: Any,
    *,
    dt: float,
    people: bool,
    leave_time: float = float("nan"),
    realtime: bool = False,
    extra: dict[str, float | int] | None = None,
    sensing: dict[str, float | int] | None = None,
    eta_lim: float = 0.6,
    cell: float = 0.02,
) -> dict[str, float | int]:
    """The ``metrics`` block of a run.

    Free space (:func:`compute_metrics`), the measured controller time
    (``cycle_time_median_us``/``p99_us``), the robot strategy's ``extra`` keys; with people:
    ``min_human_distance_m`` (ground truth, capsules), ``time_below_0.1m_s`` (cycles × dt,
    or the real cycle durations of a real-time run), ``min_link_obstacle_distance_m`` (the
    controller's distances to the obstacles it used; inf → null in JSON: never in range),
    ``position_error_after_human_leaves_m`` (max ‖e_p‖ from 2 s after ``leave_time``) and
    the sensing strategy's keys; and how optimistic the obstacles were:
    ``perceived_distance_error_max_m``, ``_p99_m``, ``perceived_distance_optimistic_fraction``
    (cycles optimistic by more than an octree ``cell``) and ``perceived_distance_cycles``, the
    controller's closest link–obstacle distance (η_lim when none in range) minus the true one,
    over the cycles with the true distance below ``eta_lim``
    (:func:`~hrica.perception.perceived_distance_error`).
    """
    m = compute_metrics(log, robot.lower, robot.upper, robot.velocity_limit)
    m["cycle_time_median_us"] = float(np.median(log.cycle_time) * 1e6)
    m["cycle_time_p99_us"] = float(np.percentile(log.cycle_time, 99) * 1e6)
    m.update(extra or {})
    if people:
        hd = log.human_distance
        m["min_human_distance_m"] = float(np.min(hd))
        if realtime:
            step_s = np.diff(log.t, append=log.t[-1] + dt)  # real cycle durations [s]
            m["time_below_0.1m_s"] = float(np.sum(step_s[hd < 0.1]))
        else:
            m["time_below_0.1m_s"] = float(np.sum(hd < 0.1) * dt)
        m["min_link_obstacle_distance_m"] = float(np.min(log.link_distance))
        after = log.t >= leave_time + 2.0
        e = np.linalg.norm(log.e_p, axis=1)
        m["position_error_after_human_leaves_m"] = (
            float(e[after].max()) if after.any() else float("nan")
        )
        m["human_leaves_at_s"] = leave_time
        from ..perception.accuracy import perceived_distance_error

        ld = log.link_distance
        seen = ld.min(axis=1) if ld.size else np.full(len(hd), eta_lim)
        m.update(perceived_distance_error(seen, hd, eta_lim, cell))
        m.update(sensing or {})
    return m


def compute_times(log: RunLog) -> dict[str, float]:
    """Measured controller time per cycle [ms]: reported beside, never used in a decision."""
    return {
        "compute_time_ms_median": float(np.median(log.cycle_time) * 1e3),
        "compute_time_ms_p99": float(np.percentile(log.cycle_time, 99) * 1e3),
    }
