"""Draw the camera presets of :mod:`hrica.scene.cameras` over the paper's workplace.

Run ``python docs/cameras.py`` (writes ``docs/cameras.png``): a top view (x–y) and a side
view (x–z) with the DIA10's capsules at the start of Experiment 1, the walk-across path of
issue 13, and each camera's field of view out to 2.5 m.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from hrica.robots.registry import load_robot  # noqa: E402
from hrica.scenarios.paper import experiment_start  # noqa: E402
from hrica.scene.cameras import CAMERA_PRESETS, camera_preset  # noqa: E402
from hrica.state import RobotState  # noqa: E402

COLOURS = {"front": "tab:blue", "side": "tab:orange", "top": "tab:green"}


def frustum(cam, reach=2.5):
    """Camera centre and the 4 corner rays' points at depth ``reach`` [m], base frame."""
    corners = [(0, 0), (cam.width - 1, 0), (cam.width - 1, cam.height - 1), (0, cam.height - 1)]
    rays = np.array([[(u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0] for u, v in corners])
    return cam.pose.translation, cam.pose.translation + reach * rays @ cam.pose.rotation.T


def main() -> None:
    robot = load_robot("dia10_left")
    st = RobotState(robot, experiment_start(1, robot))
    fig, axes = plt.subplots(1, 2, figsize=(11, 5))
    for ax, (i, j), title in zip(axes, [(0, 1), (0, 2)], ["top view (x–y)", "side view (x–z)"]):
        for c in st.capsules():
            ax.plot([c.a[i], c.b[i]], [c.a[j], c.b[j]], lw=c.radius * 100, color="0.4",
                    solid_capstyle="round", alpha=0.7)  # fmt: skip
        if j == 1:
            ax.plot([1.15, 1.15], [-1.2, 2.0], "k--", lw=1, label="walk-across (x = 1.15 m)")
            ax.add_patch(plt.Rectangle((0.35, -1.3), 0.7, 0.55, color="0.85", label="table"))
        for name in CAMERA_PRESETS:
            o, ends = frustum(camera_preset(name))
            col = COLOURS[name]
            for e in ends:
                ax.plot([o[i], e[i]], [o[j], e[j]], color=col, lw=0.8)
            ax.plot(*ends[[0, 1, 2, 3, 0]][:, [i, j]].T, color=col, lw=0.8)
            ax.plot(o[i], o[j], "o", color=col, label=name)
        ax.set_aspect("equal")
        ax.set_xlabel(["x", "y", "z"][i] + " [m]")
        ax.set_ylabel(["x", "y", "z"][j] + " [m]")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower left", fontsize=8)
    fig.suptitle("Depth-camera presets (Kinect v1, 57°×43°, drawn to 2.5 m) and the DIA10")
    fig.tight_layout()
    out = Path(__file__).with_name("cameras.png")
    fig.savefig(out, dpi=90)
    print(out)


if __name__ == "__main__":
    main()
