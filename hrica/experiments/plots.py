"""The paper's figures for a run (matplotlib, PNG): Figs 5/9, 6/10, 7/11, and link distances."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["write_plots"]


def write_plots(result: Any, folder: str | Path) -> list[Path]:
    """Write the figures of ``result`` (an :class:`ExperimentResult`) into ``folder``.

    * ``path.png``: end-effector path p against the reference p_d, y–z and x–y views
      (paper Figs 5 and 9).
    * ``errors.png``: position error components e_p [m] and ‖e_qv‖ (Figs 6 and 10).
    * ``controls.png``: joint control signals u [rad/s] (Figs 7 and 11).
    * ``distances.png``: each link's distance to the closest obstacle with η_lim marked, and
      the ground-truth robot–human distance (not in the paper).

    Returns the paths written.
    """

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    log, c = result.log, result.config
    tag = f"Experiment {c.number} ({'with' if c.avoidance else 'without'} avoidance)"
    out = []

    fig, axes = _subplots(1, 2, figsize=(10, 4.5))
    for ax, (i, j, names) in zip(axes, [(1, 2, "yz"), (0, 1, "xy")], strict=True):
        ax.plot(log.p_d[:, i], log.p_d[:, j], "k-", lw=1.5, label="$p_d$")
        ax.plot(log.p[:, i], log.p[:, j], "C0--", lw=1.0, label="$p$")
        ax.plot(log.p[0, i], log.p[0, j], "ko", ms=5, label="$p(0)$")
        ax.set_xlabel(f"{names[0]} [m]")
        ax.set_ylabel(f"{names[1]} [m]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"{tag}: end-effector path")
    out.append(_save(fig, folder / "path.png"))

    fig, axes = _subplots(2, 1, figsize=(9, 6), sharex=True)
    for k, name in enumerate("xyz"):
        axes[0].plot(log.t, log.e_p[:, k] * 1e3, lw=1.0, label=f"$e_{{p{name}}}$")
    axes[0].set_ylabel("position error [mm]")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].plot(log.t, log.e_qv_norm, "C3", lw=1.0, label=r"$\|e_{qv}\|$")
    axes[1].set_ylabel("orientation error")
    axes[1].set_xlabel("t [s]")
    axes[1].legend(loc="upper right", fontsize=8)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(f"{tag}: task errors")
    out.append(_save(fig, folder / "errors.png"))

    fig, ax = _subplots(figsize=(9, 4.5))
    for k in range(log.u.shape[1]):
        ax.plot(log.t, log.u[:, k], lw=0.9, label=f"$u_{k + 1}$")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("u [rad/s]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=7, ncol=4)
    fig.suptitle(f"{tag}: joint control signals")
    out.append(_save(fig, folder / "controls.png"))

    fig, ax = _subplots(figsize=(9, 4.5))
    eta_lim = 0.6
    for k, name in enumerate(log.link_names):
        d = np.where(np.isfinite(log.link_distance[:, k]), log.link_distance[:, k], np.nan)
        ax.plot(log.t, d, lw=1.0, label=name.removesuffix("_0"))
    if np.isfinite(log.human_distance).any():
        ax.plot(log.t, log.human_distance, "k-", lw=1.6, label="robot–human (ground truth)")
    ax.axhline(eta_lim, color="gray", ls="--", lw=1, label=r"$\eta_{lim}$")
    ax.axhline(0.0, color="red", ls=":", lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("distance [m]")
    ax.set_ylim(bottom=min(-0.02, np.nanmin(log.human_distance) - 0.02)
                if np.isfinite(log.human_distance).any() else -0.02)  # fmt: skip
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper right", fontsize=7, ncol=2)
    fig.suptitle(f"{tag}: link distance to the closest obstacle")
    out.append(_save(fig, folder / "distances.png"))
    return out


def _subplots(*args: Any, figsize: tuple[float, float], **kwargs: Any) -> tuple[Any, Any]:
    """A figure on its own Agg canvas: no pyplot, so the caller's backend (e.g. a notebook's
    inline backend) is left alone."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    return fig, fig.subplots(*args, **kwargs)


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    return path
