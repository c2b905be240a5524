"""The ``hrica`` command line: experiments, demo, benchmarks, the simulated robot service."""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from . import _cli_checks as checks
from .exceptions import HricaError, HricaWarning

__all__ = ["build_parser", "main"]


def _config(args: argparse.Namespace, number: int, **over: Any) -> Any:
    from .experiments import ExperimentConfig
    from .robots.cli import robot_spec_from_args

    same = ["filter", "distance", "seed", "velocity_aware", "safety", "cameras"]
    if number == 3:  # a person coming to the tool (issue #12)
        same += ["approach", "human_speed", "crossing_distance"]
    kw: dict[str, Any] = dict(
        number=number, robot=robot_spec_from_args(args), duration_s=args.duration,
        human=not args.no_human, avoidance=not args.no_avoidance,
        occlusion=checks.on_off(args.occlusion),  # None: the profile's
        background=checks.on_off(args.background),
        unseen=args.unseen,
        **{k: getattr(args, k) for k in same},
    )  # fmt: skip
    kw.update(over)
    return ExperimentConfig(**kw)


def _experiment(args: argparse.Namespace) -> int:
    from .experiments import run_experiment

    checks.check_output_paths(args)
    post = checks.PostProcessing()
    config = _config(args, args.number)
    if args.robot_url:
        from .experiments.remote import run_remote_experiment

        result = run_remote_experiment(
            config, args.robot_url, progress=not args.quiet, safety_log=args.safety_log
        )
    else:
        from .robots import load_robot

        with checks.viewer(lambda: load_robot(config.robot), args.meshcat, args.record, post) as v:
            result = run_experiment(
                config, progress=not args.quiet, observer=v, safety_log=args.safety_log
            )
    print(json.dumps(result.to_json_dict(), indent=2), flush=True)
    if args.json:
        result.write_json(args.json)
    if args.plot:
        from .experiments.plots import write_plots

        with post.step("figures"):
            for p in write_plots(result, args.plot):
                print(f"figure: {p}", file=sys.stderr)
    return post.exit_code()


def _demo(args: argparse.Namespace) -> int:
    from .experiments import run_experiment
    from .experiments.plots import write_plots

    out = checks.check_output_folder(args.out, "--out")
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for number in (1, 2):
        for avoidance in (False, True):
            what = f"experiment {number} {'with' if avoidance else 'without'} avoidance"
            print(f"run {len(rows) + 1} of 4: {what}", file=sys.stderr, flush=True)
            config = _config(args, number, avoidance=avoidance)
            result = run_experiment(config, progress=not args.quiet)
            name = f"experiment{number}_{'with' if avoidance else 'without'}_avoidance"
            path = result.write_json(out / f"{name}.json")
            write_plots(result, out / name)
            m = result.metrics
            human = (
                f"min human distance {m['min_human_distance_m'] * 100:6.1f} cm, "
                f"time < 10 cm {m['time_below_0.1m_s']:5.2f} s, "
                if config.human
                else ""
            )
            rows.append(
                f"experiment {number} {'with   ' if avoidance else 'without'} avoidance: "
                f"{human}rms task error {m['position_error_rms_m'] * 1e3:6.2f} mm, "
                f"final {m['position_error_final_m'] * 1e3:7.4f} mm, "
                f"non-finite commands {m['nonfinite_commands']}  -> {path}"
            )
            print(rows[-1], flush=True)
    return 0


def _bench(args: argparse.Namespace) -> int:
    from . import bench
    from ._realtime import limit_blas_threads

    limit_blas_threads(1)  # at run time: `import hrica` has loaded numpy (and its OpenBLAS)

    def viewer() -> Any:
        from .viz import measure_viewer_overhead

        return {"viewer": measure_viewer_overhead()}, lambda r: json.dumps(r["viewer"], indent=2)

    def rr() -> Any:
        from .bench.rr import format_rr_table, run_rr_bench

        return run_rr_bench(load=args.load, with_operator=args.with_operator), format_rr_table

    runners: dict[str, Callable[[], tuple[dict[str, Any], Callable[[dict[str, Any]], str]]]] = {
        "control": lambda: (bench.run_control_bench(repeats=args.repeats),
                            bench.format_control_table),
        "avoidance": lambda: (bench.run_avoidance_bench(repeats=max(args.repeats // 10, 50)),
                              bench.format_avoidance_table),
        "perception": lambda: (bench.run_perception_bench(occlusion=True),
                               bench.format_perception_table),
        "viewer": viewer,
        "rr": rr,
        "peers": lambda: (bench.run_peers_bench(), bench.format_peers_table),
    }  # fmt: skip
    which = (
        ["control", "perception", "avoidance", "viewer"] if args.which == "all" else [args.which]
    )
    doc: dict[str, Any] = {}
    for name in which:
        res, fmt = runners[name]()
        print(fmt(res), flush=True)
        doc.update(res)
    if args.json:
        checks.write_json(args.json, doc)
    return 0


def _run(args: argparse.Namespace) -> int:
    from .control.avoidance import AvoidanceController
    from .runner import CapsuleSensing, KinectSensing, ProgressObserver, perception_settings, run
    from .runner.profiles import safety_profile
    from .scenarios import Scenario

    scenario = Scenario.from_toml(args.scenario)
    if args.seed is not None:
        scenario = scenario.with_(seed=args.seed)
    avoidance = not args.no_avoidance
    controller = AvoidanceController(
        scenario.robot, avoidance=avoidance, distance=args.distance, dt=scenario.dt
    )
    if not scenario.people:
        sensing = None
    elif args.sensing == "kinect":
        settings = perception_settings(args.safety, checks.on_off(args.occlusion),
                                       checks.on_off(args.background), args.unseen)  # fmt: skip
        sensing = KinectSensing(scenario, args.filter, **settings._asdict())
    else:
        sensing = CapsuleSensing(scenario, controller.field.eta_lim)
    from .safety import PerceptionWatchdog

    watchdog = PerceptionWatchdog() if sensing is not None else None
    safety = safety_profile(args.safety, controller, fixtures=scenario.fixtures, watchdog=watchdog)
    bar = ProgressObserver(scenario.cycles, scenario.name or "run", enabled=not args.quiet)
    result = run(scenario, controller=controller, sensing=sensing, safety=safety,
                 observers=[bar], avoidance=avoidance)  # fmt: skip
    doc = result.to_json_dict(
        avoidance=avoidance, sensing=args.sensing if sensing else None,
        filter=args.filter, distance=args.distance, safety=args.safety,
    )  # fmt: skip
    if isinstance(sensing, KinectSensing):  # the perception settings used
        doc.update(occlusion=settings.occlusion, background=settings.background,
                   unseen=settings.unseen)  # fmt: skip
    if args.json:
        checks.write_json(args.json, doc)
    print(json.dumps(doc, indent=2))
    return 0


def _lazy(module: str, name: str) -> Callable[[argparse.Namespace], int]:
    """A sub-command's entry ``module.name(args)``, imported when the command runs."""

    def call(args: argparse.Namespace) -> int:
        return int(getattr(importlib.import_module(module, __package__), name)(args))

    return call


def _add_controller_options(p: argparse.ArgumentParser) -> None:
    """The controller and safety options of ``experiment``, ``demo`` and ``run``."""
    p.add_argument("--no-avoidance", action="store_true", help="disable collision avoidance")
    p.add_argument("--filter", default="exact",
                   choices=("spheres", "capsules", "cylinders", "exact"),
                   help="robot-body filter of the point cloud (default exact)")  # fmt: skip
    p.add_argument("--distance", default="exact", choices=("exact", "spheres"),
                   help="link distances: exact (Coal) or the paper's spheres")  # fmt: skip
    p.add_argument("--safety", default="off", choices=("off", "ssm", "evade"),
                   help="off: the paper's controller; ssm: watchdog + ISO/TS 15066 speed and "
                   "separation monitoring; evade: ssm + velocity dampers")  # fmt: skip
    p.add_argument("--occlusion", default=None, choices=("off", "on"),
                   help="on: the shadow behind every depth point is occupied; off: the "
                   "paper's perception (default: on with --safety ssm/evade, off with "
                   "off)")  # fmt: skip
    p.add_argument("--background", default=None, choices=("off", "on"),
                   help="on: learn each depth camera's static background at start-up (room "
                   "surfaces are no obstacles; the minimum-range rule); default: on with "
                   "--safety ssm/evade, off with off")  # fmt: skip
    p.add_argument("--unseen", default=None, choices=("free", "occupied"),
                   help="what no camera sees: free (the paper's) or occupied (an obstacle; "
                   "default: hrica.runner.UNSEEN_BY_DEFAULT of the --safety profile)")  # fmt: skip
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _add_run_options(p: argparse.ArgumentParser) -> None:
    from .robots.cli import add_robot_options

    add_robot_options(p)
    p.add_argument("--duration", type=checks.duration, default=None,
                   help="simulated time [s] (default 20 for experiment 1, 24 for 2)")  # fmt: skip
    p.add_argument("--no-human", action="store_true", help="no operator in the scene")
    _add_controller_options(p)
    p.add_argument("--velocity-aware", action="store_true",
                   help="velocity-aware end-effector escape (Flacco et al. 2012)")  # fmt: skip
    p.add_argument("--cameras", default="front",
                   help="depth cameras: front (the paper's), front,side or front,top")  # fmt: skip
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``hrica``."""
    p = argparse.ArgumentParser(
        prog="hrica",
        description="Reactive collision avoidance for redundant arms (Leite et al., ARSO 2015).",
    )
    sub = p.add_subparsers(dest="command", required=True)

    e = sub.add_parser("experiment", help="run one of the paper's experiments in simulation")
    e.add_argument(
        "number",
        type=int,
        choices=(1, 2, 3),
        help="1: regulation at p0; 2: rectangle; 3: a person comes to the tool",
    )
    e.add_argument("--approach", default="walk_across",
                   choices=("walk_across", "walk_at", "reach"),
                   help="experiment 3's operator (default walk_across)")  # fmt: skip
    e.add_argument("--human-speed", type=float, default=0.5,
                   help="experiment 3's walking speed [m/s] (default 0.5)")  # fmt: skip
    e.add_argument("--crossing-distance", type=float, default=None,
                   help="experiment 3: the walk-across line x = X, or where the person stops, "
                   "from the base [m]")  # fmt: skip
    _add_run_options(e)
    e.add_argument("--json", type=Path, default=None, help="write the result JSON here")
    e.add_argument("--plot", type=Path, default=None, help="write the paper's figures here")
    e.add_argument("--meshcat", action="store_true", help="open the live MeshCat view")
    e.add_argument("--record", type=Path, default=None, help="save the run as an HTML animation")
    e.add_argument("--safety-log", type=Path, default=None, help="write the per-cycle safety log")
    e.add_argument(
        "--robot-url",
        default=None,
        help="drive a Robot Raconteur robot, e.g. rr+tcp://127.0.0.1:58660/?service=robot",
    )
    e.set_defaults(func=_experiment)

    d = sub.add_parser("demo", help="the paper's experiments with and without avoidance")
    _add_run_options(d)
    d.add_argument("--out", default="out/demo", help="folder for JSON and figures (out/demo)")
    d.set_defaults(func=_demo)

    r = sub.add_parser("run", help="run a scenario file (TOML; see hrica.scenarios.toml)")
    r.add_argument("scenario", type=Path, help="the scenario file")
    r.add_argument("--sensing", default="kinect", choices=("kinect", "capsules"),
                   help="synthetic Kinect + perception, or the people's true capsules")  # fmt: skip
    _add_controller_options(r)
    r.add_argument("--seed", type=int, default=None, help="override the file's seed")
    r.add_argument("--json", type=Path, default=None, help="write the result JSON here")
    r.set_defaults(func=_run)

    b = sub.add_parser("bench", help="benchmarks (medians, p99, ratios)")
    b.add_argument(
        "which",
        nargs="?",
        default="all",
        choices=("control", "perception", "avoidance", "viewer", "rr", "peers", "all"),
    )
    b.add_argument("--json", type=Path, default=None, help="write the results JSON here")
    b.add_argument("--repeats", type=int, default=5000, help="timed calls per case")
    b.add_argument("--load", type=int, default=0,
                   help="rr: N CPU-bound processes beside the loop (a busy PC)")  # fmt: skip
    b.add_argument("--with-operator", action="store_true",
                   help="rr: also the remote experiment's perception process")  # fmt: skip
    b.set_defaults(func=_bench)

    k = sub.add_parser("soak", help="randomised human-approach scenarios with injected faults")
    from .safety.cli import add_soak_arguments

    add_soak_arguments(k)
    k.set_defaults(func=_lazy(".safety.cli", "soak_main"))

    from .cluster.cli import add_report_arguments, add_sweep_arguments

    w = sub.add_parser("sweep", help="soak scenarios over a grid of settings (TOML), on Ray")
    add_sweep_arguments(w)
    w.set_defaults(func=_lazy(".cluster.cli", "sweep_main"))
    r = sub.add_parser("report", help="HTML report of a sweep: contact rates and bounds")
    add_report_arguments(r)
    r.set_defaults(func=_lazy(".cluster.cli", "report_main"))

    s = sub.add_parser("serve-sim", help="serve a simulated robot over Robot Raconteur")
    try:
        from .rr.cli import add_serve_sim_arguments

        add_serve_sim_arguments(s)
    except HricaError:  # Robot Raconteur not installed: the command says how to get it
        pass
    s.set_defaults(func=_lazy(".rr.cli", "serve_sim_main"))

    from .robots.cli import register as register_robot  # hrica robot (branch yourrobot)

    register_robot(sub)
    from .replay.cli import register as register_replay  # record-sim, replay, calibrate-camera

    register_replay(sub)
    return checks.finish_parser(p)


def format_warning(message, category, filename, lineno, line=None) -> str:
    """``warnings.formatwarning`` of the ``hrica`` command: hrica's own warnings
    (:class:`~hrica.exceptions.HricaWarning`) as one line without the source line, the
    others as Python formats them."""
    if issubclass(category, HricaWarning):
        return f"hrica: warning: {message}\n"
    return _PYTHON_FORMAT_WARNING(message, category, filename, lineno, line)


_PYTHON_FORMAT_WARNING = warnings.formatwarning


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``hrica`` command."""
    args = build_parser().parse_args(argv)
    previous, warnings.formatwarning = warnings.formatwarning, format_warning
    try:
        return int(args.func(args))
    except HricaError as exc:
        print(f"hrica: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("hrica: interrupted", file=sys.stderr)
        return 130
    finally:
        warnings.formatwarning = previous


if __name__ == "__main__":  # python -m hrica.cli (python -m hrica works too)
    sys.exit(main())
