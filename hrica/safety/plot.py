"""A plot of a safety log: distances and S_p, SSM scale and watchdog, speeds, cycle times."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .log import SafetyLogData

__all__ = ["plot_safety_log"]


def plot_safety_log(
    log: SafetyLogData, path: str | Path, velocity_limit: np.ndarray | None = None
) -> Path:
    """Write a 4-panel PNG of ``log`` to ``path`` and return the path.

    Panels: minimum link distance per link with the separation S and S_p; SSM scale with the
    watchdog state and stop cycles; |u_i| / θ̇_max,i (or |u_i|); controller cycle time with
    overruns marked.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = log.t
    fig, ax = plt.subplots(4, 1, figsize=(10, 11), sharex=True)
    d = np.where(np.isfinite(log.link_distance), log.link_distance, np.nan)
    for j, name in enumerate(log.link_names):
        if np.isfinite(d[:, j]).any():
            ax[0].plot(t, d[:, j], lw=0.8, label=name)
    sep = np.where(np.isfinite(log.separation), log.separation, np.nan)
    ax[0].plot(t, sep, "k", lw=1.2, label="separation S")
    ax[0].plot(t, np.where(np.isfinite(sep), log.protective, np.nan), "r--", lw=1.2, label="S_p")
    ax[0].set_ylabel("distance [m]")
    ax[0].legend(fontsize=6, ncol=4, loc="upper right")
    ax[1].plot(t, log.ssm_scale, "b", lw=1, label="SSM scale s")
    ax[1].step(t, log.watchdog / 5.0, "m", lw=1, where="post", label="watchdog state / 5")
    ax[1].step(t, log.mode / 2.0, "g", lw=1, where="post", label="mode / 2 (1: stop)")
    ax[1].set_ylim(-0.05, 1.1)
    ax[1].legend(fontsize=7, loc="lower right")
    ratio = np.abs(log.u) if velocity_limit is None else np.abs(log.u) / velocity_limit
    ax[2].plot(t, ratio, lw=0.7)
    ax[2].set_ylabel("|u| / θ̇_max" if velocity_limit is not None else "|u| [rad/s]")
    ax[3].plot(t, log.cycle_time * 1e3, "k", lw=0.5)
    if log.overrun.any():
        ax[3].plot(t[log.overrun], log.cycle_time[log.overrun] * 1e3, "rx", label="overrun")
        ax[3].legend(fontsize=7)
    ax[3].set_ylabel("cycle [ms]")
    ax[3].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
