"""Closed-loop runs of the paper's experiments: simulated robot, controller, (human, avoidance)."""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._progress import Progress
from ..control import KinematicController
from ..exceptions import InvalidParameterError
from ..robots.registry import load_robot
from ..sim import SimulatedRobot
from ..state import RobotState
from .metrics import RunLog, compute_metrics
from .tasks import experiment_reference, experiment_start

__all__ = ["ExperimentConfig", "ExperimentResult", "run_experiment"]


@dataclass(frozen=True)
class ExperimentConfig:
    """Settings of one run; the defaults are the paper's (§VI).

    Attributes:
        number: 1 (regulation at p0) or 2 (rectangle of four waypoints).
        robot: Robot name for :func:`hrica.load_robot`.
        duration_s: Simulated time [s] (default 20 s for 1, 24 s for 2: two loops).
        control_rate_hz: Controller rate [Hz] (500).
        human: Simulate the operator and the synthetic Kinect.
        avoidance: Use the link potential and end-effector repulsion.
        kp: K_p [1/s]. ko: K_o [1/s]. alpha: α of eq 14.
        seed: Seed of every random draw (sensor noise, human variations).
    """

    number: int = 1
    robot: str = "dia10_left"
    duration_s: float | None = None
    control_rate_hz: float = 500.0
    human: bool = False
    avoidance: bool = False
    kp: float = 70.0
    ko: float = 70.0
    alpha: float = -1e-2
    seed: int = 0
    extra: dict[str, Any] = field(default_factory=dict)

    def resolved_duration(self) -> float:
        """The duration [s], with the per-experiment default filled in."""
        if self.duration_s is not None:
            return float(self.duration_s)
        return 20.0 if self.number == 1 else 24.0


@dataclass
class ExperimentResult:
    """A finished run: its configuration, metrics (the JSON contract) and the full log."""

    config: ExperimentConfig
    metrics: dict[str, float | int]
    log: RunLog

    def to_json_dict(self) -> dict[str, Any]:
        """The stable JSON document (see the README)."""
        c = self.config
        return {
            "experiment": c.number,
            "robot": c.robot,
            "avoidance": c.avoidance,
            "human": c.human,
            "duration_s": c.resolved_duration(),
            "control_rate_hz": int(c.control_rate_hz)
            if float(c.control_rate_hz).is_integer()
            else c.control_rate_hz,
            "seed": c.seed,
            "metrics": self.metrics,
        }

    def write_json(self, path: str | Path) -> Path:
        """Write :meth:`to_json_dict` to ``path``."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.to_json_dict(), indent=2) + "\n")
        return path


def _validate(config: ExperimentConfig) -> None:
    if config.number not in (1, 2):
        raise InvalidParameterError(f"experiment number must be 1 or 2, got {config.number!r}")
    if not config.resolved_duration() > 0:
        raise InvalidParameterError(f"duration_s must be > 0, got {config.duration_s!r}")
    if not config.control_rate_hz > 0:
        raise InvalidParameterError(f"control_rate_hz must be > 0, got {config.control_rate_hz!r}")
    if config.human or config.avoidance:
        raise InvalidParameterError(
            "this version runs the experiments without the operator only (human=False, "
            "avoidance=False)"
        )


def run_experiment(config: ExperimentConfig, *, progress: bool | None = None) -> ExperimentResult:
    """Run Experiment ``config.number`` closed loop and return its metrics and log.

    The loop per cycle (``dt = 1/control_rate_hz``): θ measured → ``state.update`` →
    controller step → simulated robot integrates u for dt (eq 1).
    """
    _validate(config)
    robot = load_robot(config.robot)
    dt = 1.0 / config.control_rate_hz
    cycles = round(config.resolved_duration() / dt)
    sim = SimulatedRobot(robot, experiment_start(config.number, robot), dt)
    state = RobotState(robot, sim.q)
    controller = KinematicController(robot, kp=config.kp, ko=config.ko, alpha=config.alpha, dt=dt)
    reference = experiment_reference(config.number, robot)
    log = RunLog.allocate(cycles, robot.nq, [])
    label = f"experiment {config.number}"
    with Progress(cycles, label, enabled=progress) as bar:
        for k in range(cycles):
            t = k * dt
            t0 = time.perf_counter()
            state.update(sim.q)
            ref = reference.sample(t)
            res = controller.step(state, ref)
            log.cycle_time[k] = time.perf_counter() - t0
            log.t[k] = t
            log.q[k] = state.q
            log.u[k] = res.u
            log.p[k] = ref.p_d - res.e_p
            log.p_d[k] = ref.p_d
            log.e_p[k] = res.e_p
            log.e_qv_norm[k] = res.orientation_error_norm
            sim.step(res.u)
            if k % 500 == 0:
                bar.update(k)
    metrics = compute_metrics(log, robot.lower, robot.upper, robot.velocity_limit)
    metrics["cycle_time_median_us"] = float(np.median(log.cycle_time) * 1e6)
    metrics["cycle_time_p99_us"] = float(np.percentile(log.cycle_time, 99) * 1e6)
    return ExperimentResult(config, metrics, log)


def config_dict(config: ExperimentConfig) -> dict[str, Any]:
    """The configuration as a plain dict (for logs)."""
    return asdict(config)
