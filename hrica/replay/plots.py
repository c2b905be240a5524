"""Figures of a shadow-mode replay (matplotlib, PNG, no pyplot)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..experiments.plots import _save
from .shadow import ReplayResult

__all__ = ["write_replay_plots"]


def write_replay_plots(result: ReplayResult, folder: str | Path) -> list[Path]:
    """Write the figures of a replay into ``folder``; return the paths.

    * ``distances.png``: each link's distance η to its nearest obstacle per frame [m].
    * ``commands.png``: the would-be command u per joint [rad/s] with ±u_max, and ‖f_r‖ [m/s].
    * ``obstacles.png``: obstacles per frame.
    """
    from matplotlib.figure import Figure

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    t = np.array([f.t for f in result.frames])
    out = []

    fig = Figure(figsize=(8, 4))
    ax = fig.subplots()
    d = np.array([f.link_distances for f in result.frames]).reshape(len(t), -1)
    for i, name in enumerate(result.link_names):
        if np.isfinite(d[:, i]).any():
            ax.plot(t, d[:, i], ".-", label=name)
    ax.set(xlabel="t [s]", ylabel="η [m]", title="link distance to the nearest obstacle")
    ax.grid(True, alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=7)
    out.append(_save(fig, folder / "distances.png"))

    fig = Figure(figsize=(8, 6))
    ax1, ax2 = fig.subplots(2, 1, sharex=True)
    u = np.array([f.u for f in result.frames]).reshape(len(t), -1)
    for i in range(u.shape[1]):
        ax1.plot(t, u[:, i], ".-", lw=0.8, label=f"u_{i + 1}")
    ax1.set(ylabel="u [rad/s]", title="the command the controller would have sent")
    ax1.legend(fontsize=7, ncol=4)
    ax1.grid(True, alpha=0.3)
    ax2.plot(t, [np.linalg.norm(f.f_r) for f in result.frames], ".-")
    ax2.set(xlabel="t [s]", ylabel="‖f_r‖ [m/s]")
    ax2.grid(True, alpha=0.3)
    out.append(_save(fig, folder / "commands.png"))

    fig = Figure(figsize=(8, 3))
    ax = fig.subplots()
    ax.step(t, [f.obstacles for f in result.frames], where="mid")
    ax.set(xlabel="t [s]", ylabel="obstacles", title="obstacles per frame")
    out.append(_save(fig, folder / "obstacles.png"))
    return out
