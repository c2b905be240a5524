"""Benchmarks behind ``hrica bench``: medians, p99 and ratios against same-run baselines."""

from .control import format_control_table, run_control_bench

__all__ = ["format_control_table", "run_control_bench"]
