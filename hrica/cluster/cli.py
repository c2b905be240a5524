"""``hrica sweep`` and ``hrica report``, and the ``--ray`` option of ``hrica soak``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

__all__ = [
    "add_ray_arguments",
    "add_report_arguments",
    "add_sweep_arguments",
    "ray_target",
    "report_main",
    "sweep_main",
]


def add_ray_arguments(parser: argparse.ArgumentParser) -> None:
    """``--ray [ADDRESS]`` and ``--workers N``."""
    parser.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help="run the scenarios as Ray tasks: a local Ray started for the run (no ADDRESS, or "
        "RAY_ADDRESS if set), or the cluster at ADDRESS (needs `pip install 'hrica[cluster]'`)",
    )
    parser.add_argument(
        "--workers", type=int, default=None, help="workers of a local Ray (default: the cores)"
    )


def ray_target(args: argparse.Namespace) -> bool | str:
    """What ``--ray`` asks for: False (serial), True (local, or RAY_ADDRESS) or an address."""
    if args.ray is None:
        return False
    return True if args.ray == "local" else str(args.ray)


def add_sweep_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``hrica sweep`` options."""
    parser.add_argument("config", type=Path, help="sweep file (TOML; see hrica.cluster.sweep)")
    parser.add_argument(
        "--out",
        type=Path,
        default=Path("out/sweep/results.parquet"),
        help="results table, .parquet or .csv (default out/sweep/results.parquet); "
        "rows already in it are skipped (resume)",
    )
    add_ray_arguments(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def sweep_main(args: argparse.Namespace) -> int:
    """Run the sweep; print a one-line JSON summary."""
    from .sweep import Sweep, run_sweep

    sweep = Sweep.from_toml(args.config)
    summary = run_sweep(
        sweep,
        args.out,
        ray=ray_target(args),
        workers=args.workers,
        progress=False if args.no_progress else None,
    )
    b = summary.batch
    print(json.dumps({
        "table": str(summary.table), "rows": summary.rows, "skipped_done": summary.skipped,
        "ran": summary.ran, "engine": b.backend, "workers": b.workers,
        "retried": [list(k) for k in b.retried],
        "failed": {f"{k[0]}:{k[1]}": v for k, v in b.failed.items()},
        "interrupted": b.interrupted, "wall_time_s": round(b.wall_time_s, 1),
    }))  # fmt: skip
    return 130 if b.interrupted else (1 if b.failed else 0)


def add_report_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``hrica report`` options."""
    parser.add_argument("results", type=Path, help="results table of `hrica sweep`")
    parser.add_argument(
        "--out", type=Path, default=Path("out/report"), help="folder of the page (out/report)"
    )


def report_main(args: argparse.Namespace) -> int:
    """Write the report page; print its path."""
    from .report import write_report

    page = write_report(args.results, args.out)
    print(page, file=sys.stdout)
    return 0
