"""``hrica serve-sim``: the simulated robot as a Robot Raconteur service (wired by hrica.cli)."""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import threading

from .._realtime import freeze_gc, perception_cpus, promote
from ..exceptions import HricaError
from ..robots.cli import add_robot_options, robot_from_args
from .server import DEFAULT_PORT, SimRobotServer

__all__ = ["STATS_PREFIX", "add_serve_sim_arguments", "serve_sim_main"]

STATS_PREFIX = "hrica serve-sim stats: "
"""Start of the last stdout line of ``serve-sim``: its clock's figures as JSON."""

#: Real-time priority of the simulated robot's threads (above the client's 40: the robot's
#: clock comes first, as on a real robot controller).
SERVICE_PRIORITY = 45


def add_serve_sim_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the ``serve-sim`` options to ``parser``."""
    add_robot_options(parser)  # the robot to simulate, as every command takes it
    parser.add_argument(
        "--port", type=int, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT}; 0: any)"
    )
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="127.0.0.1 (default, loopback only) or 0.0.0.0 (all interfaces: needs "
        "--password-file)",
    )
    parser.add_argument(
        "--password-file",
        default=None,
        help="Robot Raconteur password file; every client must then authenticate",
    )
    parser.add_argument(
        "--command-timeout",
        type=float,
        default=0.020,
        help="the robot stops when the last velocity command is older than this [s]",
    )
    parser.add_argument("--rate", type=float, default=500.0, help="simulation rate [Hz]")
    parser.add_argument(
        "--exit-with-parent",
        action="store_true",
        help="stop serving when the process that started this one exits (used by "
        "SimServiceProcess: a killed benchmark or test leaves no real-time robot behind)",
    )
    parser.add_argument(
        "--no-realtime",
        action="store_true",
        help="do not run the robot's threads in the real-time class (SCHED_FIFO, where the "
        "OS permits it)",
    )


def serve_sim_main(args: argparse.Namespace) -> int:
    """Serve until SIGINT/SIGTERM; print the URL first. Return the exit status."""
    try:
        robot = robot_from_args(args.robot, args)
        if not args.rate > 0:
            raise HricaError(f"--rate must be > 0 Hz, got {args.rate}")
        server = SimRobotServer(
            robot,
            port=args.port,
            host=args.host,
            password_file=args.password_file,
            dt=1.0 / args.rate,
            command_timeout=args.command_timeout,
            start=False,
        )
    except HricaError as exc:
        print(f"hrica serve-sim: {exc}", file=sys.stderr)
        return 2
    freeze_gc()  # no full collection walks the set-up's objects mid-run (40-150 ms each)
    promotion = None
    if not args.no_realtime:  # off the control loop's CPU, in case the loop runs here too
        promotion = promote(SERVICE_PRIORITY, perception_cpus(), reset_on_fork=False)
    server.service.start()  # the clock thread inherits the real-time class
    stop = threading.Event()

    def _stop(signum: int, frame: object) -> None:
        stop.set()

    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    auth = " (authentication required)" if server.authenticated else ""
    where = "loopback only" if server.loopback else "all interfaces"
    policy = "normal (--no-realtime)" if promotion is None else promotion.policy
    if promotion is not None and promotion.cpus is not None:
        policy += f" on CPUs {sorted(promotion.cpus)}"
    print(f"hrica serve-sim: {robot.name} at {server.url} [{where}]{auth}", flush=True)
    print(f"hrica serve-sim: scheduling {policy}", file=sys.stderr, flush=True)
    parent = os.getppid()
    try:
        while not stop.wait(0.2):
            if args.exit_with_parent and os.getppid() != parent:
                break  # the parent died: this process was re-parented
    finally:
        server.close()
        for s, h in previous.items():
            signal.signal(s, h)
        stats = dict(server.service.stats(), scheduling=policy)
        print(STATS_PREFIX + json.dumps(stats), flush=True)
    return 0
