"""Timing helpers shared by the benchmarks."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

__all__ = ["summarize", "time_calls"]


def time_calls(
    fn: Callable[[], object], repeats: int, warmup: int = 50, pause: float = 0.0
) -> np.ndarray:
    """Wall time of ``repeats`` calls of ``fn`` [s], shape (repeats,), after ``warmup`` calls
    (with ``pause`` [s] of sleep, not timed, after each)."""
    for _ in range(warmup):
        fn()
    out = np.empty(repeats)
    clock = time.perf_counter
    for i in range(repeats):
        t0 = clock()
        fn()
        out[i] = clock() - t0
        if pause:
            time.sleep(pause)
    return out


def summarize(seconds: np.ndarray) -> dict[str, float]:
    """Median and p99 of call times, in microseconds."""
    return {
        "median_us": float(np.median(seconds) * 1e6),
        "p99_us": float(np.percentile(seconds, 99) * 1e6),
    }
