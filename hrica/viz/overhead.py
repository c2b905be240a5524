"""Cost of the live view to a 500 Hz control loop (a benchmark for ``hrica bench``)."""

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
    """Cycle times of a fixed-period loop with and without a throttled :class:`LiveView`.

    Each cycle busy-waits ``work`` [s] (a stand-in for the controller), then, in the viewer
    run, calls ``view.update(...)`` with the pose, the link arrows, f_r and (every 15th cycle,
    ≈ a 33 Hz camera) a labelled cloud of ``n_points``; the loop sleeps to the next multiple
    of ``period``. Also times a throttled no-op ``update`` and a drawn frame on their own.

    Returns:
        ``baseline_*`` and ``viewer_*`` statistics (``cycle_median_ms``, ``cycle_p99_ms``,
        ``cycle_max_ms``, ``busy_median_ms``, ``busy_p99_ms``, ``overruns``: cycles whose
        work + update exceeded the period), ``noop_update_us`` (median of a throttled
        call), ``frame_update_ms`` (median of a drawn frame, cloud included) and
        ``frame_update_no_cloud_ms``, ``frames_drawn``.
    """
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

    baseline = _loop(cycles, period, work, lambda i: None)
    out: dict[str, float] = {f"baseline_{k}": v for k, v in baseline.items()}
    with LiveView(robot, rate_hz=rate_hz, max_points=n_points) as view:
        drawn = [0]

        def step(i: int) -> None:
            q = q0 + 0.1 * np.sin(i * period)
            cloud = (points, labels) if i % 15 == 0 else None
            if view.update(q, link_repulsion=link, ee_repulsion=(wl[-1], wo[-1]), cloud=cloud):
                drawn[0] += 1

        with_view = _loop(cycles, period, work, step)
        out.update({f"viewer_{k}": v for k, v in with_view.items()})
        out["frames_drawn"] = drawn[0]
        noop = []
        view.update(q0, force=True)
        for _ in range(2000):
            t = time.perf_counter()
            view.update(q0, link_repulsion=link)
            noop.append(time.perf_counter() - t)
        out["noop_update_us"] = float(np.median(noop) * 1e6)
        full, light = [], []
        for _ in range(30):
            t = time.perf_counter()
            view.update(q0, link_repulsion=link, ee_repulsion=(wl[-1], wo[-1]),
                        cloud=(points, labels), force=True)  # fmt: skip
            full.append(time.perf_counter() - t)
            t = time.perf_counter()
            view.update(q0, link_repulsion=link, ee_repulsion=(wl[-1], wo[-1]), force=True)
            light.append(time.perf_counter() - t)
        out["frame_update_ms"] = float(np.median(full) * 1e3)
        out["frame_update_no_cloud_ms"] = float(np.median(light) * 1e3)
    return out
