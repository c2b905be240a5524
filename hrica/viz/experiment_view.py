"""A viewer for closed-loop runs: feeds :class:`LiveView` and :class:`Recorder` from each cycle."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from ..avoidance.potential import potential_gradient_scale
from ..robots.robot import Robot
from .cloud_layers import cloud_labels
from .live_view import LiveView
from .recorder import Recorder, RecordingInfo

__all__ = ["ExperimentView", "link_repulsion_arrays"]


def link_repulsion_arrays(step: Any) -> dict[str, Any] | None:
    """The per-link arrow data of one controller step (closest obstacle of each link).

    The arrow direction is the normal n (obstacle → link), the direction in which the link's
    potential pushes it; the length grows with the repulsion |∂U/∂η| and saturates:
    ``m = s / (s + s_ref)`` with s_ref the value at η = 0.1 m, so arrows stay readable from
    η_lim down to contact.
    """
    field = getattr(step, "field", None)
    if field is None:
        return None
    d = field.distances
    n_l = d.distances.shape[0]
    dist = np.full(n_l, np.inf)
    pl = np.full((n_l, 3), np.nan)
    po = np.full((n_l, 3), np.nan)
    nrm = np.zeros((n_l, 3))
    mag = np.zeros(n_l)
    if d.distances.shape[1]:
        masked = np.where(d.within, d.distances, np.inf)
        k = masked.argmin(axis=1)
        rows = np.arange(n_l)
        hit = np.isfinite(masked[rows, k])
        dist[hit] = masked[rows, k][hit]
        pl[hit] = d.points_link[rows, k][hit]
        po[hit] = d.points_obstacle[rows, k][hit]
        nrm[hit] = d.normals[rows, k][hit]
        s = np.abs(field.scales[rows, k])
        eta_ref = 0.1  # s_ref = |s(η_ref)| of the link potential (k = 5), kept > 0
        s_ref = max(-potential_gradient_scale(eta_ref, 5.0, d.eta_lim), 5.0 / eta_ref**2 * 1e-9)
        mag[hit] = (s / (s + s_ref))[hit]
    nrm[~np.isfinite(dist)] = [0.0, 0.0, 1.0]
    return {
        "witness_link": pl,
        "witness_obstacle": po,
        "directions": nrm,
        "magnitudes": mag,
        "distances": dist,
        "eta_lim": d.eta_lim,
    }


class ExperimentView:
    """An observer for :func:`hrica.experiments.run_experiment`.

    Draws the live view (throttled to ``rate_hz`` of wall time) and, with ``record``, adds a
    frame to a recording every ``1/rate_hz`` of *simulated* time, so the saved page plays at
    the speed of the run whatever the simulation's own speed.

    Args:
        robot: The robot of the run.
        live: Open a live MeshCat view (its URL is :attr:`url`).
        record: Path of the standalone HTML recording to write at :meth:`close`.
        rate_hz: Frame rate of the view and of the recording [Hz].
        host: Interface of the MeshCat server (loopback by default).
        human_meshes: Draw the operator with example-robot-data's STL meshes in the live view
            (the recording keeps the capsules).
    """

    def __init__(
        self,
        robot: Robot,
        *,
        live: bool = True,
        record: str | Path | None = None,
        rate_hz: float = 30.0,
        host: str = "127.0.0.1",
        human_meshes: bool = True,
    ) -> None:
        self.robot = robot
        self.human_meshes = bool(human_meshes)
        self.view = LiveView(robot, host=host, rate_hz=rate_hz) if live else None
        self.recorder = Recorder(robot, fps=rate_hz) if record is not None else None
        self.record_path = Path(record) if record is not None else None
        self._period = 1.0 / rate_hz
        self._next_frame = 0.0
        self._cloud: tuple[np.ndarray, np.ndarray] | None = None
        #: Side of the shadow cells drawn [m] (the perception's octree resolution).
        self.shadow_resolution = 0.02

    @property
    def url(self) -> str | None:
        """URL of the live view (None without one)."""
        return self.view.url if self.view is not None else None

    def show_reference(self, path: np.ndarray | None, target: Any) -> None:
        """Draw the reference path and target frame once."""
        if self.view is not None and path is not None:
            self.view.show_reference(path, target)

    def __call__(self, info: Any) -> None:
        if info.perception is not None:
            res = info.perception
            self._cloud = (res.points, cloud_labels(res.fate, res.cluster))
        step = info.step
        rep = link_repulsion_arrays(step)
        ee = None
        if step.repulsion is not None:
            ee = (step.repulsion.ee_position, step.repulsion.f_r)
        layers = dict(
            cloud=self._cloud, link_repulsion=rep, ee_repulsion=ee, humans=info.humans or None
        )
        if self.view is not None and self.view.due():
            live = dict(layers, **self._live_only(info))
            poses = getattr(info, "human_poses", None)
            if self.human_meshes and poses:
                self.view.update(info.state.q, human_poses=poses, **dict(live, humans=None))
            else:
                self.view.update(info.state.q, **live)
        if self.recorder is not None and info.t + 1e-12 >= self._next_frame:
            self._next_frame += self._period
            self.recorder.add_frame(info.state.q, **layers)

    def _live_only(self, info: Any) -> dict[str, Any]:
        """The live view's extra layers (not recorded): the perception's shadow cells when
        occlusion is on, and the evasion layer's pairs near their bound with the tool's
        deviation from its reference."""
        out: dict[str, Any] = {}
        res = info.perception
        shadow = getattr(res, "shadow", None) if res is not None else None
        if shadow is not None and len(shadow):
            out["shadow"] = (shadow, self.shadow_resolution)
        evasion = getattr(getattr(info, "safe", None), "evasion", None)
        if evasion is not None:
            from .constraints import constraint_picture

            ref = getattr(info.reference, "p_d", None)
            out["constraints"] = constraint_picture(evasion, info.state.ee_position, ref)
        return out

    def close(self) -> RecordingInfo | None:
        """Write the recording (if any) and close the live view; return the recording's info."""
        out = None
        if self.recorder is not None and self.record_path is not None:
            out = self.recorder.save_html(self.record_path)
        if self.view is not None:
            self.view.close()
        return out
