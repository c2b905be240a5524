"""The ``hrica`` command line: experiments and benchmarks."""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .exceptions import HricaError

__all__ = ["main"]


def _experiment(args: argparse.Namespace) -> int:
    from .experiments import ExperimentConfig, run_experiment

    config = ExperimentConfig(
        number=args.number,
        robot=args.robot,
        duration_s=args.duration,
        human=not args.no_human,
        avoidance=not args.no_avoidance and not args.no_human,
        seed=args.seed,
    )
    result = run_experiment(config, progress=not args.quiet)
    doc = result.to_json_dict()
    if args.json:
        result.write_json(args.json)
    print(json.dumps(doc, indent=2))
    return 0


def _demo(args: argparse.Namespace) -> int:
    from .experiments import ExperimentConfig, run_experiment

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for number in (1, 2):
        config = ExperimentConfig(number=number, duration_s=args.duration)
        result = run_experiment(config, progress=not args.quiet)
        path = result.write_json(out / f"experiment{number}.json")
        m = result.metrics
        rows.append(
            f"experiment {number}: rms error {m['position_error_rms_m'] * 1e3:7.3f} mm, "
            f"final {m['position_error_final_m'] * 1e3:7.4f} mm, "
            f"min joint margin {m['joint_limit_margin_min_rad']:.3f} rad, "
            f"non-finite commands {m['nonfinite_commands']}  -> {path}"
        )
    print("\n".join(rows))
    return 0


def _bench(args: argparse.Namespace) -> int:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from . import bench

    runners = {
        "control": lambda: (
            bench.run_control_bench(repeats=args.repeats),
            bench.format_control_table,
        ),
        "avoidance": lambda: (
            bench.run_avoidance_bench(repeats=max(args.repeats // 10, 50)),
            bench.format_avoidance_table,
        ),
    }
    which = list(runners) if args.which == "all" else [args.which]
    doc: dict[str, Any] = {}
    for name in which:
        res, fmt = runners[name]()
        print(fmt(res))
        doc.update(res)
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``hrica``."""
    p = argparse.ArgumentParser(
        prog="hrica",
        description="Reactive collision avoidance for redundant arms (Leite et al., ARSO 2015).",
    )
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("experiment", help="run one of the paper's experiments in simulation")
    e.add_argument("number", type=int, choices=(1, 2), help="1: regulation at p0; 2: rectangle")
    e.add_argument("--robot", default="dia10_left", help="robot name (default dia10_left)")
    e.add_argument("--duration", type=float, default=None, help="simulated time [s]")
    e.add_argument("--no-human", action="store_true", help="no operator in the scene")
    e.add_argument("--no-avoidance", action="store_true", help="disable collision avoidance")
    e.add_argument("--seed", type=int, default=0, help="seed of every random draw")
    e.add_argument("--json", type=Path, default=None, help="write the result JSON here")
    e.add_argument("--quiet", action="store_true", help="no progress bar")
    e.set_defaults(func=_experiment)

    d = sub.add_parser("demo", help="run the paper's experiments on the default scene")
    d.add_argument("--out", default="out/demo", help="folder for JSON results (default out/demo)")
    d.add_argument("--duration", type=float, default=None, help="simulated time per run [s]")
    d.add_argument("--quiet", action="store_true", help="no progress bar")
    d.set_defaults(func=_demo)

    b = sub.add_parser("bench", help="benchmarks (medians, p99, ratios)")
    b.add_argument("which", nargs="?", default="all", choices=("control", "avoidance", "all"))
    b.add_argument("--json", type=Path, default=None, help="write the results JSON here")
    b.add_argument("--repeats", type=int, default=5000, help="timed calls per case")
    b.set_defaults(func=_bench)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hrica`` command."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except HricaError as exc:
        print(f"hrica: error: {exc}", file=sys.stderr)
        return 2
