"""``hrica soak``: the command-line entry of :func:`~hrica.cluster.run_soak_parallel`."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .. import _cli_checks as checks
from .soak import MUST_BE_ZERO, SAFETY_MODES, SoakConfig
from .ssm import SSMParameters

__all__ = ["add_soak_arguments", "soak_main"]


def add_soak_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``hrica soak`` options to ``parser``."""
    parser.add_argument("--scenarios", type=checks.count, default=200, help="number of scenarios N")
    parser.add_argument("--seed", type=int, default=0, help="base seed S")
    parser.add_argument("--json", type=Path, default=None, help="write the summary JSON here")
    parser.add_argument(
        "--duration", type=checks.duration, default=2.5, help="simulated s per scenario"
    )
    parser.add_argument("--safety", choices=SAFETY_MODES, default="ssm", help="safety layer")
    parser.add_argument(
        "--kinect-every", type=int, default=10, help="every k-th scenario renders frames (0: none)"
    )
    parser.add_argument(
        "--human-speed", type=float, nargs=2, default=(0.5, 1.6), metavar=("LO", "HI")
    )
    parser.add_argument(
        "--stop-distance", type=float, nargs=2, default=(1.3, 1.8), metavar=("LO", "HI")
    )
    parser.add_argument(
        "--ssm-human-speed", type=float, default=1.6, help="v_h assumed by the SSM [m/s]"
    )
    parser.add_argument("--fault-probability", type=checks.probability, default=0.5,
                        help="probability of faults in a scenario, in [0, 1]")  # fmt: skip
    parser.add_argument(
        "--path-clearance", type=float, default=0.0, help="walking paths keep this from p0 [m]"
    )
    parser.add_argument("--occlusion", choices=("off", "on"), default=None,
                        help="Kinect scenarios: on: the shadow behind every depth point is "
                        "occupied; off: the paper's perception (default: on with --safety "
                        "ssm/evade, off otherwise)")  # fmt: skip
    parser.add_argument("--background", choices=("off", "on"), default=None,
                        help="Kinect scenarios: on: learn each camera's static background "
                        "at start-up (default: on with --safety ssm/evade, off "
                        "otherwise)")  # fmt: skip
    parser.add_argument("--unseen", choices=("free", "occupied"), default=None,
                        help="Kinect scenarios: what no camera sees (default: the profile's, "
                        "hrica.runner.UNSEEN_BY_DEFAULT)")  # fmt: skip
    parser.add_argument("--cameras", default="",
                        help="Kinect scenarios' cameras as presets, e.g. front,side (default: "
                        "the scenario's Kinect)")  # fmt: skip
    parser.add_argument("--log-dir", type=Path, default=None, help="save every safety log here")
    parser.add_argument("--first", type=int, default=0, help="index of the first scenario")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    from ..cluster.cli import add_ray_arguments

    add_ray_arguments(parser)


def soak_main(args: argparse.Namespace) -> int:
    """Run the soak; print the summary; exit code 1 if a must-be-zero count is not zero."""
    checks.check_output_paths(args)
    if args.json is not None:  # run_soak rewrites it after every scenario
        args.json.parent.mkdir(parents=True, exist_ok=True)
    same = ("scenarios", "seed", "safety", "kinect_every", "fault_probability", "path_clearance",
            "cameras")  # fmt: skip
    cfg = SoakConfig(
        duration_s=args.duration, human_speed=tuple(args.human_speed),
        stop_distance=tuple(args.stop_distance),
        occlusion=checks.on_off(args.occlusion),  # None: the profile's
        background=checks.on_off(args.background),
        unseen=args.unseen,
        ssm=SSMParameters(human_speed=args.ssm_human_speed),
        log_dir=None if args.log_dir is None else str(args.log_dir),
        **{k: getattr(args, k) for k in same},
    )  # fmt: skip
    from ..cluster.cli import ray_target
    from ..cluster.soak import run_soak_parallel

    doc = run_soak_parallel(
        cfg, ray=ray_target(args), workers=args.workers, first=args.first,
        progress=False if args.no_progress else True, partial=args.json,
    )  # fmt: skip
    text = json.dumps(doc, indent=2, default=str) + "\n"
    summary = {k: v for k, v in doc.items() if k != "details"}
    summary["wall_time_s"] = round(doc["details"]["wall_time_s"], 1)
    print(json.dumps(summary), file=sys.stdout, flush=True)
    if args.json is not None:
        args.json.write_text(text)
    if doc["details"].get("backend", {}).get("interrupted"):
        return 130  # the finished scenarios are in the JSON
    return 1 if any(doc[k] for k in MUST_BE_ZERO) else 0
