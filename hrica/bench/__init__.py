"""Benchmarks behind ``hrica bench``: medians, p99 and ratios against same-run baselines."""

from .avoidance import format_avoidance_table, run_avoidance_bench
from .control import format_control_table, run_control_bench
from .peers import format_peers_table, run_peers_bench
from .perception import format_perception_table, run_perception_bench

__all__ = [
    "format_avoidance_table",
    "format_control_table",
    "format_peers_table",
    "format_perception_table",
    "run_avoidance_bench",
    "run_control_bench",
    "run_peers_bench",
    "run_perception_bench",
]
