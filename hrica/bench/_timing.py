"""Timing helpers shared by the benchmarks."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable, Iterable, Mapping

import numpy as np
from numpy.typing import NDArray

__all__ = ["interleaved_rounds", "round_stats", "stats_ns", "summarize", "time_calls", "time_each"]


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


def time_each(
    fn: Callable[[object], object],
    items: Iterable[object],
    cpu: list[int] | None = None,
    check: Callable[[object], None] | None = None,
) -> list[int]:
    """Wall time of ``fn(x)`` for each x of ``items`` [ns], with the garbage collector off;
    with ``cpu``, its thread CPU time [ns] is appended there too; ``check`` is called on each
    result, untimed."""
    out = []
    enabled = gc.isenabled()
    gc.disable()
    try:
        for x in items:
            c0 = time.thread_time_ns()
            t0 = time.perf_counter_ns()
            r = fn(x)
            out.append(time.perf_counter_ns() - t0)
            if cpu is not None:
                cpu.append(time.thread_time_ns() - c0)
            if check is not None:
                check(r)
    finally:
        if enabled:
            gc.enable()
    return out


def summarize(seconds: np.ndarray) -> dict[str, float]:
    """Median and p99 of call times, in microseconds."""
    return {
        "median_us": float(np.median(seconds) * 1e6),
        "p99_us": float(np.percentile(seconds, 99) * 1e6),
    }


def stats_ns(samples_ns: list[int]) -> dict[str, float]:
    """Median, p99 and mean [µs] and the count of times given in nanoseconds."""
    us = np.asarray(samples_ns, dtype=float) / 1e3
    return {
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "mean_us": float(us.mean()),
        "n": len(us),
    }


def round_stats(blocks: list[list[int]]) -> dict[str, object]:
    """:func:`stats_ns` over every round's times [ns] and ``round_medians_us``, each round's
    median [µs]."""
    out: dict[str, object] = dict(stats_ns([t for block in blocks for t in block]))
    out["round_medians_us"] = [float(np.median(b)) / 1e3 for b in blocks]
    return out


def interleaved_rounds(
    variants: Mapping[str, Callable[[NDArray[np.int64]], list[int]]],
    steps: int,
    rounds: int,
    reference: Callable[[NDArray[np.int64]], list[int]],
) -> tuple[dict[str, list[list[int]]], list[list[int]]]:
    """Round-robin timing of variants that run on the same machine at the same time.

    The steps 0 … ``steps``−1 are split into ``rounds`` consecutive blocks; in round r every
    variant runs block r (``variants[name](block)`` returns the block's times [ns]), then the
    ``reference`` does (the machine's speed in the same round). The order of the variants
    turns by one each round, so that no variant is always the one that runs first after the
    reference (with the caches of the others). The garbage collector is off during the rounds.

    Returns:
        The times [ns] of each variant per round, and those of the reference.
    """
    names = list(variants)
    blocks = [b for b in np.array_split(np.arange(int(steps)), max(1, int(rounds))) if len(b)]
    times: dict[str, list[list[int]]] = {name: [] for name in names}
    ref: list[list[int]] = []
    enabled = gc.isenabled()
    gc.disable()
    try:
        for r, block in enumerate(blocks):
            turn = r % len(names) if names else 0
            for name in names[turn:] + names[:turn]:
                times[name].append(list(variants[name](block)))
            ref.append(list(reference(block)))
    finally:
        if enabled:
            gc.enable()
    return times, ref
