"""The benchmarks' round-robin timing (``hrica.bench._timing.interleaved_rounds``)."""

from __future__ import annotations

import gc

import numpy as np

from hrica.bench._timing import interleaved_rounds, stats_ns


def test_interleaved_rounds_run_every_block_once_and_turn_the_order():
    calls: list[tuple[str, list[int], bool]] = []

    def variant(name):
        def run(block):
            calls.append((name, block.tolist(), gc.isenabled()))
            return [len(name)] * len(block)

        return run

    times, ref = interleaved_rounds({n: variant(n) for n in "abc"}, 7, 3, variant("ref"))
    rounds = [calls[i : i + 4] for i in range(0, len(calls), 4)]
    assert [[c[0] for c in r] for r in rounds] == [
        ["a", "b", "c", "ref"], ["b", "c", "a", "ref"], ["c", "a", "b", "ref"],
    ]  # fmt: skip
    for name in "abc":  # each variant ran steps 0..6 once, in order, in three blocks
        blocks = [c[1] for c in calls if c[0] == name]
        assert [k for b in blocks for k in b] == list(range(7))
        assert [len(b) for b in times[name]] == [3, 2, 2]
    assert [len(b) for b in ref] == [3, 2, 2]
    assert not any(c[2] for c in calls)  # the collector is off while timing
    assert gc.isenabled()


def test_stats_of_nanosecond_times_are_in_microseconds():
    s = stats_ns(list(range(1000, 101000, 1000)))
    assert s["n"] == 100
    assert s["median_us"] == np.median(np.arange(1, 101))
    assert s["p99_us"] == np.percentile(np.arange(1, 101), 99)
