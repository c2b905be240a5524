"""Metrics of a closed-loop run: the ``metrics`` block of the experiment JSON."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

__all__ = ["RunLog", "compute_metrics"]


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

    @classmethod
    def allocate(cls, cycles: int, n: int, links: list[str]) -> RunLog:
        """Preallocate a log of ``cycles`` records for ``n`` joints and ``links``."""
        z = np.zeros
        return cls(
            z(cycles), z((cycles, n)), z((cycles, n)), z((cycles, 3)), z((cycles, 3)),
            z((cycles, 3)), z(cycles), z(cycles), np.full((cycles, len(links)), np.inf),
            np.full(cycles, np.nan), z(cycles), list(links),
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
