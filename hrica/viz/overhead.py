"""Cost of the live view to a 500 Hz control loop (a benchmark for ``hrica bench viewer``)."""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from .._validation import positive
from ..robots.registry import load_robot
from .live_view import LiveView

__all__ = ["measure_viewer_overhead"]


def _busy(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def _loop(cycles: int, period: float, work: float, step: Any) -> dict[str, float]:
    starts = np.empty(cycles)
    busy = np.empty(cycles)
    nxt = time.perf_counter()
    for i in range(cycles):
        t0 = time.perf_counter()
        starts[i] = t0
        _busy(work)
        step(i)
        busy[i] = time.perf_counter() - t0
        nxt += period
        delay = nxt - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        else:
            nxt = time.perf_counter()  # overrun: restart the schedule
    cyc = np.diff(starts)
    return {
        "cycle_median_ms": float(np.median(cyc) * 1e3),
        "cycle_p99_ms": float(np.percentile(cyc, 99) * 1e3),
        "cycle_max_ms": float(cyc.max() * 1e3),
        "busy_median_ms": float(np.median(busy) * 1e3),
        "busy_p99_ms": float(np.percentile(busy, 99) * 1e3),
        "overruns": int((busy > period).sum()),
    }


def measure_viewer_overhead(
    robot_name: str = "dia10_left",
    *,
    cycles: int = 1000,
    period: float = 0.002,
    work: float = 0.0002,
    rate_hz: float = 30.0,
    n_points: int = 5000,
) -> dict[str, float]:
    """Cycle times of a fixed-period loop without a viewer, with a background-drawn
    :class:`LiveView` (the default) and with one drawing in the loop's own thread.

    Each cycle busy-waits ``work`` [s] (a stand-in for the controller), then, in the viewer
    runs, calls ``view.update(...)`` (throttled to ``rate_hz``) with the pose, the link
    arrows, f_r and (every 15th cycle, ≈ a 33 Hz camera) a labelled cloud of ``n_points``;
    the loop sleeps to the next multiple of ``period``. Also times the ``update`` calls
    themselves: a throttled no-op, a handed-over frame (background) and a drawn frame
    (caller's thread).

    Returns:
        For each of ``baseline_`` (no viewer), ``background_`` and ``sync_``:
        ``cycle_median_ms``, ``cycle_p99_ms``, ``cycle_max_ms`` (start-to-start period),
        ``busy_median_ms``, ``busy_p99_ms`` (work + update), ``overruns`` (cycles whose work +
        update exceeded ``period``). Plus ``noop_update_us`` (median of a throttled call),
        ``background_update_us`` / ``background_update_p99_us`` (an ``update`` that hands a
        frame with a cloud to the worker), ``background_frames_submitted``,
        ``background_frames_drawn``, ``background_frames_merged`` (frames the worker had no
        time for, merged into the next), ``sync_frames_drawn``, ``sync_frame_ms`` (median
        of a frame drawn in the caller's thread, cloud included) and
        ``sync_frame_no_cloud_ms``.
    """
    from ..bench._timing import time_calls

    period = positive(period, "period")
    work = positive(work, "work", allow_zero=True)
    robot = load_robot(robot_name)
    rng = np.random.default_rng(0)
    q0 = robot.q_home.copy()
    n_links = len(robot.collision_model.geometryObjects)
    wl = rng.normal(size=(n_links, 3)) * 0.3 + [0.5, 0.3, 1.0]
    wo = wl + rng.normal(size=(n_links, 3)) * 0.1
    link = dict(
        witness_link=wl, witness_obstacle=wo, directions=wl - wo,
        magnitudes=rng.uniform(0, 1, n_links), distances=rng.uniform(0, 0.6, n_links),
        eta_lim=0.5,
    )  # fmt: skip
    points = rng.normal(size=(n_points, 3)) * 0.3 + [1.0, 0.3, 1.0]
    labels = rng.integers(-3, 3, n_points)
    ee = (wl[-1], wo[-1])

    out: dict[str, float] = {
        f"baseline_{k}": v for k, v in _loop(cycles, period, work, lambda i: None).items()
    }
    for mode in ("background", "sync"):
        with LiveView(
            robot, rate_hz=rate_hz, max_points=n_points, background=mode == "background"
        ) as view:

            def step(i: int, view: LiveView = view) -> None:
                q = q0 + 0.1 * np.sin(i * period)
                cloud = (points, labels) if i % 15 == 0 else None
                view.update(q, link_repulsion=link, ee_repulsion=ee, cloud=cloud)

            def frame(cloud: Any = (points, labels), view: LiveView = view) -> None:
                view.update(q0, link_repulsion=link, ee_repulsion=ee, cloud=cloud, force=True)

            out.update({f"{mode}_{k}": v for k, v in _loop(cycles, period, work, step).items()})
            view.flush()
            counts = view.frame_counts
            if mode == "background":
                out["background_frames_submitted"] = counts.submitted
                out["background_frames_drawn"] = counts.drawn
                out["background_frames_merged"] = counts.merged
                handed = time_calls(frame, 200, 0, period)
                out["background_update_us"] = float(np.median(handed) * 1e6)
                out["background_update_p99_us"] = float(np.percentile(handed, 99) * 1e6)
                view.update(q0, force=True)
                noop = time_calls(lambda: view.update(q0, link_repulsion=link), 2000, 0)
                out["noop_update_us"] = float(np.median(noop) * 1e6)
                view.flush()
            else:
                out["sync_frames_drawn"] = counts.drawn
                full = time_calls(frame, 30, 0)
                light = time_calls(lambda: frame(cloud=None), 30, 0)
                out["sync_frame_ms"] = float(np.median(full) * 1e3)
                out["sync_frame_no_cloud_ms"] = float(np.median(light) * 1e3)
    return out
